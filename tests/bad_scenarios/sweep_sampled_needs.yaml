name: sweep_sampled_needs
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  cells:
    - {rewards.noise_sd: 0.1}
