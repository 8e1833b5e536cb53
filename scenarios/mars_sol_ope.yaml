# Off-policy evaluation (docs/ope.md): the study's baseline world logged by three
# randomised policies with exact propensities. Two sols instead of seven (592 requests
# per run) so that 500 runs (100 groups of 5, each group one independent evaluation)
# stay modest on a shared machine; `mission-sim evaluate results/mars_sol_ope --logging
# eg01 --policy linucb_hybrid --truth` then judges the estimates against the truth.
name: mars_sol_ope
description: Study baseline world, randomised loggers for off-policy evaluation
clock:
  tick_minutes: 5
  hours_per_day: 24.66
  days_per_year: 668.6
  duration_days: 2
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks: [navigate, manipulate, handle_sample]
failures:
  mode: periodic
  every_ticks: 1
policies:
  - name: epsilon_greedy
    label: eg01
    epsilon: 0.1
  - name: epsilon_greedy
    label: eg03
    epsilon: 0.3
  - name: softmax
    temperature: 0.5
runs: 500
seed: 2018
