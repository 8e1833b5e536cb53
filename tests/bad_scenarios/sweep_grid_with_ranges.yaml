name: sweep_grid_with_ranges
actors: {crew: 1, ground: 1}
sweep:
  grid:
    rewards.noise_sd: [0.1, 0.2]
  ranges:
    humans.proficiency_step: [0.0, 0.1]
