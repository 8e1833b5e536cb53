name: sweep_range_order
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  samples: 8
  ranges:
    humans.proficiency_step: [0.1, 0.01]
    humans.proficiency_cap: {low: 0, high: 10, log: true}
    rewards.noise_sd: [0.1]
