# Task mode (robots with task queues and busy assistants) with dust storms in
# which the link to Earth goes down: requests wait for a free crew member.
#   mission-sim --import examples/world_process/dust_storm.py examples/world_process/storm_tasks.yaml
name: storm_tasks
description: two robots on a survey task queue; dust storms close EVA and cut the link to Earth
clock:
  tick_minutes: 5
  duration_days: 2
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks:
  - {name: navigate, duration_minutes: 40, failure_probability: 0.15}
  - {name: manipulate, duration_minutes: 20, failure_probability: 0.3}
  - {name: handle_sample, duration_minutes: 15, failure_probability: 0.25}
failures:
  mode: tasks
  robots: [Rover-1, Rover-2]
tasks:
  default:
    queue: [navigate, manipulate, handle_sample]
    repeat: true
assistance:
  duration:
    crew: {distribution: lognormal, mean_minutes: 25, sd_minutes: 15}
    ground: {distribution: exponential, mean_minutes: 15}
policies:
  - name: random
  - name: linucb_hybrid
world_processes:
  - name: dust_storm
    every_hours: 12
    lasts_hours: 6
    ground_link_down: true
runs: 4
seed: 2018
output:
  dir: results/storm_tasks
