# Study mode (the paper's baseline world, 2 days) with dust storms: every run's
# world has its storms, and every policy of a run faces the same storms.
#   mission-sim --import examples/world_process/dust_storm.py examples/world_process/storm_study.yaml
name: storm_study
description: mars_sol for 2 sols with dust storms that close EVA and degrade the link to Earth
clock:
  tick_minutes: 5
  hours_per_day: 24.66
  days_per_year: 668.6
  duration_days: 2
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
failures:
  mode: periodic
  every_ticks: 1
policies:
  - name: random
  - name: informed_static
  - name: linucb_hybrid
world_processes:
  - name: dust_storm
    every_hours: 12
    lasts_hours: 6
    ground_extra_cost: 60
runs: 10
seed: 2018
output:
  dir: results/storm_study
