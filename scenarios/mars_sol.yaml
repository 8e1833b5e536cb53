# The study's baseline (McGuire et al. 2018, section V): 2 crew + 2 ground
# controllers, 3 subtask types, one failure every 5 minutes for 7 sols, the
# study's five policies. The study used 500 Monte Carlo runs; 100 finish in
# well under a minute here (`--runs 500` for the full study).
name: mars_sol
description: Study baseline, 2 crew + 2 ground controllers
clock:
  tick_minutes: 5
  hours_per_day: 24.66
  days_per_year: 668.6
  duration_days: 7
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks: [navigate, manipulate, handle_sample]
failures:
  mode: periodic
  every_ticks: 1
policies:
  - name: random
  - name: uninformed_static
  - name: informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: klempucb
    c: 5.0
    reward_max: 2.5
    bins: 50
runs: 100
seed: 2018
