name: sequential_replaced
actors: {crew: 1, ground: 1}
analysis:
  sequential: {half_width: 300, min_runs: 5, block: 1}
