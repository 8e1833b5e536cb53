# Where does learning win? The README's headline (the informed static table beats
# hybrid LinUCB) holds under the study's literal proficiency rule: +0.1 per
# assignment, no cap. This sweep maps where it flips, over four fields at once: a
# Latin hypercube of 64 cells (sweep.design: lhs, seeded from the study's seed, its
# strata paired by scipy's random-cd optimisation) over
#   humans.proficiency_step  0 to 0.1 per assignment (the study's value is the top)
#   humans.proficiency_cap   1.2 to 200, on a log scale (200 is beyond what 7 sols
#                            reach: ~70 for one always-asked actor, so the top of the
#                            range is the study's "no cap")
#   actors.crew              1 to 4 crew members (whole numbers, each 16 times)
#   drift.sd_per_sol         0 to 0.1: every hidden weight drifts by this per sol
# (2 ground controllers throughout), with hybrid LinUCB and the discounted LinUCB
# (the learner that forgets, the best of ours where the world drifts: docs/model.md
# section 6.2) against the informed table. Every cell runs the same worlds (the
# study's seed), and within a cell the policies see the same worlds run by run, so
# sweep.csv's differences are paired by run.
# stop: each cell stops at the first look (after 10, 20, ..., 100 runs, in run order)
# at which both paired differences from informed_static are known to +-300 (a 95%
# confidence sequence, docs/model.md section 12), or at 100 runs. study.json and
# sweep.csv (runs, runs_asked, stop_reason) say where each stopped. output.keep: runs
# keeps each cell's runs.csv (a few kB) instead of its per-event ledger (up to 10 GB
# for the whole design): the map, sweep.csv and the rule need nothing else.
# The answer, the map and the runs each cell needed: docs/regimes.md.
# Deviation from the study: at most 100 runs per cell (it used 500), three policies.
# Run it with --no-figures for the map alone in a few minutes (each of 64 cells'
# own figures take longer than its runs): mission-sim analyze then draws everything.
name: regimes
description: where learning beats the informed static table, over proficiency step and cap, crew size and drift
clock:
  duration_days: 7
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
failures: {mode: periodic, every_ticks: 1}
policies:
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: linucb_discounted
    gamma: 0.99
analysis:
  crossover_policy: linucb_hybrid
  crossover_reference: informed_static
runs: 100
seed: 2018
output:
  trace_run: null
  keep: runs  # runs.csv per cell, not 10 GB of per-event ledgers
stop: {half_width: 300, min_runs: 10, block: 10}
sweep:
  design: lhs
  samples: 64
  optimization: random-cd  # strata paired to near-zero correlations (a plain LHS of
  # this seed correlated crew and step by 0.29: every 4-crew cell a fast learner's)
  ranges:
    humans.proficiency_step: [0.0, 0.1]
    humans.proficiency_cap: {low: 1.2, high: 200, log: true}
    actors.crew: [1, 4]
    drift.sd_per_sol: [0.0, 0.1]
