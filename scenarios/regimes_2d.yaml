# Where does learning win? The README's headline (the informed static table beats
# hybrid LinUCB) holds under the study's literal proficiency rule: +0.1 per
# assignment, no cap. scenarios/sensitivity.yaml shows it flips when that growth is
# capped or zero. This sweep looks for the boundary between those corners: 24 cells
# of a Latin hypercube (sweep.design: lhs, seeded from the study's seed) over
#   humans.proficiency_step  0 to 0.1 per assignment (the study's value is the top)
#   humans.proficiency_cap   1.2 to 200, sampled on a log scale (200 is beyond what
#                            7 sols reach: ~70 for one always-asked actor, so the top
#                            of the range is the study's "no cap")
# Every cell runs the same worlds (the study's seed), and within a cell both policies
# see the same worlds run by run, so sweep.csv's differences are paired by run.
# figures/regimes.png is the map: the winner of each cell by final regret, and the
# paired difference linucb_hybrid - informed_static. Measured result: docs/model.md
# section 12.
# stop: each cell stops at the first look (after 10, 20, ..., 100 runs, in run order)
# at which the paired difference linucb_hybrid - informed_static is known to +-300
# (a 95% confidence sequence, docs/model.md section 12), or at 100 runs: cells where
# the two are close stop after 10 to 30 runs, cells the table wins by thousands run
# longer. study.json and sweep.csv (runs, runs_asked, stop_reason) say where each
# stopped. Deviation from the study: at most 100 runs per cell (it used 500), two
# policies.
name: regimes_2d
description: where hybrid LinUCB beats the informed static table, over proficiency step and cap
clock:
  duration_days: 7
actors: {crew: 2, ground: 2}
subtasks: [navigate, manipulate, handle_sample]
failures: {mode: periodic, every_ticks: 1}
policies:
  - informed_static
  - name: linucb_hybrid
    alpha: 1.0
runs: 100
seed: 2018
output:
  trace_run: null
stop: {half_width: 300, min_runs: 10, block: 10}
sweep:
  design: lhs
  samples: 24
  ranges:
    humans.proficiency_step: [0.0, 0.1]
    humans.proficiency_cap: {low: 1.2, high: 200, log: true}
