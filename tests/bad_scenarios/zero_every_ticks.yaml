name: zero_every
actors: {crew: 1}
failures:
  mode: periodic
  every_ticks: 0
