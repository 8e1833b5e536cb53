name: sweep_list_without_cells
actors: {crew: 1, ground: 1}
sweep:
  design: list
  grid:
    rewards.noise_sd: [0.1, 0.2]
