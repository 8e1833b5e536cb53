name: sweep_range_values
actors: {crew: 1, ground: 1}
sweep:
  design: lhs
  samples: 8
  ranges:
    humans.proficiency_step: [-1, 0.1]
    humans.meal_hours: [1, 2]
    actors.crew: [1.2, 1.8]
    runs: [1, 5]
