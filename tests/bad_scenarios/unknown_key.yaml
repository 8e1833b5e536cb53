name: unknown_key
actors:
  crew: 1
  ground: 1
clock:
  duraton_days: 0.1
runs: 2
