# One abrupt change of the crew (issue 31): the study's baseline world with proficiency
# capped at 2 (as in crew_drift.yaml), no random walk, and Hab-1, the informed table's
# choice for handle_sample, injured at sol 3.5 (every reward weight x 0.2). The table,
# fixed from an omniscient pass over the whole run, cannot follow the change; the
# drift-aware learners forget what Hab-1 was (docs/model.md section 6.2).
name: crew_injury
description: One abrupt change of the crew; drift-aware and conservative learners against the table
clock:
  tick_minutes: 5
  duration_days: 7
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks: [navigate, manipulate, handle_sample]
humans:
  proficiency_cap: 2.0
failures:
  mode: periodic
  every_ticks: 1
drift:
  sd_per_sol: 0.0
  steps:
    - {sol: 3.5, actor: Hab-1, change: scale, scale: 0.2}   # injury
policies:
  - name: informed_static
  - name: linucb_hybrid
  - name: linucb_discounted
    gamma: 0.99
  - name: sliding_linucb
    window: 200
  - name: m_ucb
  - name: conservative_linucb
    alpha: 0.1
analysis:
  crossover_policy: sliding_linucb
  crossover_reference: linucb_hybrid
runs: 40
seed: 2018
