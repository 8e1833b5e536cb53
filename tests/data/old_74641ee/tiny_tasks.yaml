name: tiny_tasks
clock:
  duration_days: 0.2
actors:
  crew: [Hab-1]
  ground: [Earth-1]
subtasks: [navigate, manipulate]
failures:
  mode: tasks
  robots: [R1, R2]
tasks:
  default:
    queue: [navigate, manipulate]
  duration_distribution: fixed
policies:
  - name: random
  - name: informed_static
runs: 2
seed: 5
