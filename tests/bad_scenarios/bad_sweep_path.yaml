name: bad_sweep
actors: {crew: 1, ground: 1}
sweep:
  grid:
    humans.meal_hours: [2, 3]
