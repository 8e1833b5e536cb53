name: sweep_optimization_unknown
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  samples: 4
  optimization: lloyd
  ranges:
    humans.proficiency_step: [0.0, 0.1]
