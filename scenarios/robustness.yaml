# Robustness (McGuire et al. 2018, section V): each crew member's location
# transition table is drawn, per run, from a Dirichlet prior centred on the
# default table (model-spec section 3): row r ~ Dirichlet(concentration * P[r])
# over the row's non-zero entries (zero entries stay zero). Larger concentration
# = closer to the default table. The study does not give its concentration, so
# three are swept: 10 (strong perturbation), 100 (the field's default) and 1000
# (mild), and `null` (no prior: the unperturbed table) is a cell of the same
# sweep, so that every crossover is compared with a baseline of the same runs,
# seeds and run count (the +-5 SE bands, and so the crossover, depend on the
# number of runs).
#
# Under the literal human model (proficiency +0.1 per assignment, no cap) LinUCB
# never crosses below the informed static table (docs/reproduction.md), so a
# crossover cannot be compared. The second `humans` value, proficiency_step 0
# (no learning), is the variant under which the crossover does occur; it is a
# deviation from the literal model, made only so that the study's robustness
# claim can be tested at all, and is reported as such.
#
# 100 runs per cell, as in the study. random is left out (it is far behind in
# every setting and adds run time); the other four study policies are kept.
name: robustness
description: Dirichlet-perturbed crew transition tables vs the default table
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
runs: 100
seed: 2018
output:
  trace_run: null
sweep:
  grid:
    humans:
      - {}
      - {proficiency_step: 0.0}
    crew.transition_prior:
      - null
      - {concentration: 10.0}
      - {concentration: 100.0}
      - {concentration: 1000.0}
