# Step 3: a cost structure of our own. Each (actor, subtask) pair gets a fixed cost
# drawn from rewards.cost; waking someone (asleep or off duty) costs 50 more instead
# of the study's 100, pulling someone off an EVA 20 instead of 10. Ground controllers
# are more often right (their success counts are drawn from 6..12).
name: outpost
description: 3 crew + 3 controllers, cheaper wake-ups, dearer EVA interruptions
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
rewards:
  population_seed: 4
  cost: [2.0, 6.0]
  asleep_penalty: 50.0
  eva_penalty: 20.0
  ground_successes: [6, 12]
runs: 20
seed: 11
