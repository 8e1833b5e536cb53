# Sensitivity of the study's central comparison (hybrid LinUCB vs the informed
# static table) to two things the study leaves implicit:
#
# 1. The learning curve. The literal model raises an actor's proficiency for a
#    subtask type by 0.1 at every assignment, without a cap, and multiplies the
#    benefit by it. A static table gives one actor ~690 assignments per type in
#    7 sols, so that actor's proficiency reaches ~70 and its reward (and the
#    oracle's, which is computed from the same state) grows many-fold; a bandit
#    that spreads assignments keeps proficiencies low. The `humans` variants:
#      {}                         the literal model (step 0.1, no cap)
#      proficiency_cap: 2         learning saturates at twice the start
#      proficiency_cap: 10        ... at ten times the start
#      proficiency_step: 0.01     learning ten times slower
#      proficiency_step: 0        no learning (proficiency stays 1)
#    A whole `humans` block is swept (rather than step x cap factorially) so
#    that no two cells are the same model (a cap is moot when the step is 0).
#
# 2. What the policy sees (context.actor). The reward model always uses the
#    study's four actor features; only the policies' context changes:
#      the study's four features
#      + proficiency (known to whoever makes the assignments)
#      + proficiency + location (asleep/off-duty indicator, on-EVA indicator)
#
# Nothing here changes the reward model's values or the regret metric.
# Deviation from the study: 30 runs per cell (the study used 500) to keep the
# 15 cells within minutes on a 2-core machine; random is left out (it is far
# behind in every cell of the baseline and adds run time).
name: sensitivity
description: LinUCB vs informed static across proficiency dynamics and policy context
clock:
  duration_days: 7
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
failures: {mode: periodic, every_ticks: 1}
policies:
  - uninformed_static
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: klempucb
    c: 5.0
    reward_max: 2.5
    bins: 50
runs: 30
seed: 2018
output:
  trace_run: null
sweep:
  grid:
    humans:
      - {}
      - {proficiency_cap: 2.0}
      - {proficiency_cap: 10.0}
      - {proficiency_step: 0.01}
      - {proficiency_step: 0.0}
    context.actor:
      - [time_awake, time_in_location, time_since_food, stress]
      - [time_awake, time_in_location, time_since_food, stress, proficiency]
      - [time_awake, time_in_location, time_since_food, stress, proficiency, asleep, loc_eva]
