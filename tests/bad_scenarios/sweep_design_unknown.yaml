name: sweep_design_unknown
actors: {crew: 1, ground: 1}
sweep:
  design: random
  grid:
    rewards.noise_sd: [0.1, 0.2]
