# The study's second baseline (McGuire et al. 2018, section V): 10 crew + 10
# ground controllers, otherwise exactly the 2 + 2 baseline (scenarios/mars_sol.yaml):
# 3 subtask types, one failure every 5 minutes for 7 sols, the study's five
# policies with their default parameters, the literal human model (proficiency
# +0.1 per assignment, no cap). Actors are named Crew-1..Crew-10 and
# Ground-1..Ground-10 by the `{crew: N, ground: M}` shorthand.
# The study used 500 Monte Carlo runs; 100 are the default here because every
# decision scores 20 actors (`--runs 500` for the full study).
name: mars_sol_10x10
description: Study baseline, 10 crew + 10 ground controllers
clock:
  tick_minutes: 5
  hours_per_day: 24.66
  days_per_year: 668.6
  duration_days: 7
actors:
  crew: 10
  ground: 10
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
