# Where does learning win, across four factors? scenarios/regimes.yaml maps the
# informed static table against hybrid LinUCB over proficiency step and cap; this
# Latin hypercube of 64 cells (sweep.design: lhs) adds crew size and drift rate:
#   humans.proficiency_step  0 to 0.1 per assignment (the study's value is the top)
#   humans.proficiency_cap   1.2 to 200, on a log scale (200: no cap within 7 sols)
#   actors.crew              1 to 4 crew members (whole numbers, each 16 times)
#   drift.sd_per_sol         0 to 0.1: every hidden weight drifts by this per sol
# (2 ground controllers throughout). sweep.csv holds each cell's winner and paired
# difference, figures/regimes.png the difference against each field, sensitivity.csv
# (with the 'sensitivity' extra) first-order Sobol indices of the four fields.
# Measured result: docs/model.md section 12.
# stop: a cell stops once its paired difference is known to +-300 (5 to 8 runs); with
# 3 and 4 crew a run's final regret varies by thousands, so most cells run all 8.
# Deviation from the study: 8 runs per cell (it used 500), two policies, to keep the
# 64 cells near 4 minutes on a 2-core machine (run it with --no-figures: the
# figures of 64 cells take longer than their runs).
name: regimes_4d
description: where hybrid LinUCB beats the informed table, over proficiency step and cap, crew size and drift
clock:
  duration_days: 7
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
failures: {mode: periodic, every_ticks: 1}
policies:
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
runs: 8
seed: 2018
output:
  trace_run: null
stop: {half_width: 300, min_runs: 5, block: 1}
sweep:
  design: lhs
  samples: 64
  ranges:
    humans.proficiency_step: [0.0, 0.1]
    humans.proficiency_cap: {low: 1.2, high: 200, log: true}
    actors.crew: [1, 4]
    drift.sd_per_sol: [0.0, 0.1]
