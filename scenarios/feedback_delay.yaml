# When does a policy learn what its choice earned? Task mode near solar conjunction
# (a 42-minute light round trip to the ground), four rovers sharing 2 crew and 2
# ground controllers, run twice on the same worlds: with the reward told at the
# decision (the study's assumption, `immediate`) and when the help and its round trip
# end (`on_completion`, the task-mode default): requests raised meanwhile are decided
# without it. docs/model.md section 9.2 gives the measurement.
name: feedback_delay
description: Four rovers near conjunction, immediate against on-completion feedback
clock:
  tick_minutes: 5
  duration_days: 7
actors:
  crew: [Hab-1, Hab-2]
  ground: [Earth-1, Earth-2]
subtasks:
  - {name: navigate, duration_minutes: 40, failure_probability: 0.3}
  - {name: manipulate, duration_minutes: 20, failure_probability: 0.4}
  - {name: handle_sample, duration_minutes: 15, failure_probability: 0.35}
failures:
  mode: tasks
  robots: [Rover-1, Rover-2, Rover-3, Rover-4]
tasks:
  duration_distribution: lognormal
  duration_cv: 0.5
  default:
    repeat: true
    goals:
      - name: leg
        tasks:
          - {name: drive, subtasks: [navigate, navigate]}
      - name: site
        tasks:
          - {name: core, subtasks: [manipulate, handle_sample]}
assistance:
  duration:
    crew: {distribution: lognormal, mean_minutes: 25, sd_minutes: 15}
    ground: {distribution: exponential, mean_minutes: 15}
  idle_cost_per_hour: 2.0
light_time:
  phase_days: 390      # about solar conjunction: ~21 min one way
policies:
  - name: random
  - name: informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: linucb_discounted
  - name: klempucb
sweep:
  grid:
    assistance.feedback: [immediate, on_completion]
runs: 20
seed: 2018
