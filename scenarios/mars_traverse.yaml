# Two rovers on a traverse (task mode), sharing busy assistants, with Earth
# light-time near solar conjunction. Beyond the study: see README "Beyond the study".
name: mars_traverse
description: Two rovers with task queues, capacity-1 assistants, light-time near conjunction
clock:
  tick_minutes: 5
  duration_days: 7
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
  duration_distribution: lognormal
  duration_cv: 0.5
  plans:
    Rover-1:
      repeat: true
      goals:
        - name: leg
          tasks:
            - {name: drive, subtasks: [navigate, navigate, navigate]}
        - name: site
          tasks:
            - {name: approach, subtasks: [navigate]}
            - {name: core, subtasks: [manipulate, handle_sample]}
    Rover-2:
      repeat: true
      goals:
        - name: survey
          tasks:
            - {name: scan, subtasks: [navigate, manipulate]}
        - name: cache
          tasks:
            - {name: stow, subtasks: [handle_sample, handle_sample, navigate]}
assistance:
  duration:
    crew: {distribution: lognormal, mean_minutes: 25, sd_minutes: 15}
    ground: {distribution: exponential, mean_minutes: 15}
  by_subtask:
    navigate:   # route replanning: quicker from the ground team's maps
      crew: {distribution: lognormal, mean_minutes: 20, sd_minutes: 10}
      ground: {distribution: exponential, mean_minutes: 10}
  # robot idle hours (wait + mean help + round trip) cost 2 units an hour
  idle_cost_per_hour: 2.0
light_time:
  phase_days: 390      # about solar conjunction: ~21 min one way
policies:
  - name: random
  - name: uninformed_static
  - name: informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: klempucb
runs: 50
seed: 2018
