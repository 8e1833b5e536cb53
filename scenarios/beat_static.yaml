# Trying to beat the informed static table honestly, under the literal model.
#
# The reward model, the human model (proficiency +0.1 per assignment, no cap)
# and the regret metric are the study's, untouched. Only what the policies SEE
# changes: context.actor adds each actor's current proficiency (a function
# of the assignments the policy itself made, so nothing hidden) and two location
# indicators (asleep or off duty; out on EVA), which a mission's own schedule
# knows. The static tables ignore the context, so they are exactly as in the
# baseline.
#
# Policies:
#   informed_static, uninformed_static  the study's lookup tables (benchmarks)
#   linucb_hybrid                       the study's bandit, given the same context
#   proficiency_ucb                     policies/exploit.py: LinUCB on
#                                       reward / proficiency, one model per
#                                       situation segment (asleep / EVA / other),
#                                       scored times the known proficiency
#
# Honesty of the evaluation: proficiency_ucb's alpha (0.1) was chosen on study
# seed 2018 with populations 1-3 (20 runs each, alphas 0, 0.01, 0.03, 0.1, 0.3, 1;
# lambda 0.1 or 1). This scenario uses a different study seed (7) and adds two reward
# populations never used for tuning (4, 5): rewards.population_seed draws a new
# set of hidden weights and costs for every actor, i.e. a different crew.
#
# 50 runs per population (the study used 500 for its baseline).
name: beat_static
description: A learning policy vs the informed static table, literal model, five crews
clock:
  duration_days: 7
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
failures: {mode: periodic, every_ticks: 1}
context:
  actor: [time_awake, time_in_location, time_since_food, stress, proficiency, asleep, loc_eva]
policies:
  - uninformed_static
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: proficiency_ucb
    alpha: 0.1
    lambda_: 1.0
runs: 50
seed: 7
output:
  trace_run: null
# the crossover the analysis reports: the new policy against the informed table
analysis:
  crossover_policy: proficiency_ucb
  crossover_reference: informed_static
sweep:
  grid:
    rewards.population_seed: [1, 2, 3, 4, 5]
