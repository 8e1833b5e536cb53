name: sweep_bad_value
actors: {crew: 1, ground: 1}
sweep:
  grid:
    clock.duration_days: [0.1, -1]
