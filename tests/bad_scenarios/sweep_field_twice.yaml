name: sweep_field_twice
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  samples: 4
  grid:
    humans.proficiency_step: [0.0, 0.1]
  ranges:
    humans.proficiency_step: [0.0, 0.1]
