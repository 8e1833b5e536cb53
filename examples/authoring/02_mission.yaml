# Step 2: the mission: 3 sols, a failure every 10 minutes, four subtask types,
# two robots, and the features the policies see.
name: outpost
description: 3 crew + 3 controllers, four subtask types, two robots
clock:
  tick_minutes: 5
  duration_days: 3
actors:
  crew: [Ada, Ben, Cy]
  ground: [Houston-1, Houston-2, Houston-3]
subtasks: [navigate, drill, repair_arm, handle_sample]
failures:
  mode: periodic
  every_ticks: 2
  robots: [rover, arm]
runs: 20
seed: 11
