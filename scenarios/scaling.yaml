# Scalability (McGuire et al. 2018, section V, Fig. 8): the crossover event (the
# first event after which hybrid LinUCB's mean cumulative regret stays more than
# 5 standard errors below the informed static table's) for every combination of
# actor count and subtask-type count. The study reports it growing linearly in both.
#
# Grid: 4, 8, 12, 16, 20 actors, split evenly between crew and ground
# controllers (the whole `actors` block is swept so that the split stays even),
# x 1, 3, 5, 7, 9 subtask types (`subtasks: N` names them type-1..type-N).
# 25 cells, each a sub-folder of the output with its own ledger; the analysis
# prints the crossover per cell and fits crossover ~ a + b*actors + c*types.
#
# This is the literal human model (proficiency +0.1 per assignment, no cap).
# Under it LinUCB never crosses below the informed static table in the baseline
# (docs/reproduction.md: the static table's actors grow ~70-fold in proficiency),
# and longer runs make that worse, not better. 14 sols (twice the study's 7)
# are simulated so that "not enough events" is not the reason; the variant in
# which the crossover does occur is scenarios/scaling_no_learning.yaml, the same
# grid without the proficiency step.
#
# Deviations from the study, for a shared 2-core machine: 20 runs per cell (the
# study used 500), and only the two policies that the crossover compares.
name: scaling
description: Crossover vs actor count x subtask-type count (literal human model)
clock:
  duration_days: 14
actors: {crew: 2, ground: 2}
subtasks: 3
failures: {mode: periodic, every_ticks: 1}
policies:
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
runs: 20
seed: 2018
output:
  trace_run: null
sweep:
  grid:
    actors:
      - {crew: 2, ground: 2}
      - {crew: 4, ground: 4}
      - {crew: 6, ground: 6}
      - {crew: 8, ground: 8}
      - {crew: 10, ground: 10}
    subtasks: [1, 3, 5, 7, 9]
