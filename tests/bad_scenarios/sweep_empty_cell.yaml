name: sweep_empty_cell
actors: {crew: 1, ground: 1}
sweep:
  grid:
    actors.crew: [0, 1]
    actors.ground: [0, 1]
