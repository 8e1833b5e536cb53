name: stop_bounds
actors: {crew: 1, ground: 1}
stop:
  half_width: 0
  min_runs: 1
  block: 0
  relative: maybe
