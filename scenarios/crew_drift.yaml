# The study's baseline world, but the humans change: every reward weight drifts
# slowly, one crew member is injured at sol 2.5 and another is replaced at sol 4.5.
# Proficiency is capped at 2 so that learning by doing (unbounded in the study)
# does not swamp the drift. Beyond the study: see README "Beyond the study".
name: crew_drift
description: Drifting and step-changing reward weights; stationary vs discounted LinUCB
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
  sd_per_sol: 0.05
  step_hours: 1.0
  steps:
    - {sol: 2.5, actor: Hab-1, change: scale, scale: 0.3}   # injury
    - {sol: 4.5, actor: Hab-2, change: redraw}              # a new crew member
policies:
  - name: random
  - name: informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: linucb_discounted
    gamma: 0.99
  - name: klempucb
analysis:
  crossover_policy: linucb_discounted
  crossover_reference: linucb_hybrid
runs: 40
seed: 2018
