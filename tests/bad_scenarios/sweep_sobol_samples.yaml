name: sweep_sobol_samples
actors: {crew: 1, ground: 1}
sweep:
  design: sobol
  samples: 20
  ranges:
    humans.proficiency_step: [0.0, 0.1]
