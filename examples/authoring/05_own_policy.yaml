# Step 5: a policy of our own (my_policy.py), next to the others. Validate and run
# with --import examples/authoring/my_policy.py (it runs that file: trust it).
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
policies:
  - informed_static
  - uninformed_static
  - name: linucb_hybrid
    alpha: 0.5
  - name: lints
    label: lints_ridge1
  - name: lints
    label: lints_ridge10
    lambda_: 10.0
  - name: awake_mean
    optimism: 5.0
analysis:
  crossover_policy: linucb_hybrid
  crossover_reference: informed_static
runs: 20
seed: 11
