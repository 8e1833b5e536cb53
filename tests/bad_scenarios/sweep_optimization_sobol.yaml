name: sweep_optimization_sobol
actors: {crew: 1, ground: 1}
sweep:
  design: sobol
  samples: 4
  optimization: random-cd
  ranges:
    humans.proficiency_step: [0.0, 0.1]
