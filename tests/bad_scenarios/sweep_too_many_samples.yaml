name: sweep_too_many_samples
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  samples: 400
  grid:
    rewards.noise_sd: [0.1, 0.2, 0.3]
  ranges:
    humans.proficiency_step: [0.0, 0.1]
