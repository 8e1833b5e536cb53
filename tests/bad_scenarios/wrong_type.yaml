name: wrong_type
actors: {crew: 1, ground: 1}
clock:
  tick_minutes: five
runs: 2
