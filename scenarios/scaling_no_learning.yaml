# Scalability, variant in which the crossover occurs: the grid of
# scenarios/scaling.yaml (4, 8, 12, 16, 20 actors split evenly x 1, 3, 5, 7, 9
# subtask types, 14 sols, 20 runs per cell, informed_static vs linucb_hybrid)
# with humans.proficiency_step: 0, i.e. an actor's proficiency stays 1.
#
# Why this deviation from the literal model: under the literal model (+0.1 per
# assignment, no cap) the informed static table's actors become ~70 times as
# proficient as anyone else, the hybrid LinUCB never crosses below it in any
# cell, and a crossover-vs-size figure would have no points
# (docs/reproduction.md). Without the proficiency step the reward depends only
# on the actors' state and the environment, which is the setting in which the
# study's scaling claim can be tested at all. Of the learning-curve variants in
# scenarios/sensitivity.yaml it is the one with the earliest crossover (about
# event 300 in the 2 + 2 baseline; a cap of 2 crosses at about event 1200,
# which would need far longer runs in the large cells).
name: scaling_no_learning
description: Crossover vs actor count x subtask-type count (no proficiency learning)
clock:
  duration_days: 14
actors: {crew: 2, ground: 2}
subtasks: 3
failures: {mode: periodic, every_ticks: 1}
humans:
  proficiency_step: 0.0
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
