name: tiny
clock:
  duration_days: 0.1
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks: [navigate, manipulate]
failures:
  mode: periodic
  every_ticks: 3
policies:
  - name: random
  - name: informed_static
  - name: linucb_hybrid
runs: 3
seed: 11
