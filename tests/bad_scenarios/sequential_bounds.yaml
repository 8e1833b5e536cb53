name: sequential_bounds
actors: {crew: 1, ground: 1}
analysis:
  sequential:
    half_width: 0
    min_runs: 1
