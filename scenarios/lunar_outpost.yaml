# A lunar outpost (task mode): 3 crew, 3 robots and 2 ground controllers, 14 Earth
# days of a 708.7-hour lunar day, with the Earth 1.3 light-seconds away. The body's
# day (light and season) and the crew's 24-hour day are kept apart: see docs/model.md
# section 2, "Which clock each field follows".
name: lunar_outpost
description: Lunar outpost, 3 crew + 3 robots + 2 ground controllers, 1.3 s light delay
clock:
  tick_minutes: 5
  hours_per_day: 708.7     # a lunar solar day (synodic month): light and season
  days_per_year: 12.37     # lunar days in an Earth year (the Moon's seasons are weak)
  duration_days: null
  duration_hours: 336      # 14 Earth days
  crew_day_hours: 24       # the crew keeps Earth's day: schedules and drift steps
actors:
  crew: [Base-1, Base-2, Base-3]
  ground: [Houston-1, Houston-2]
subtasks:
  - {name: navigate, duration_minutes: 30, failure_probability: 0.15}
  - {name: manipulate, duration_minutes: 20, failure_probability: 0.3}
  - {name: handle_sample, duration_minutes: 15, failure_probability: 0.25}
failures:
  mode: tasks
  robots: [Rover-1, Rover-2, Driller]
tasks:
  duration_distribution: lognormal
  duration_cv: 0.5
  plans:
    Rover-1:
      repeat: true
      goals:
        - name: traverse
          tasks:
            - {name: drive, subtasks: [navigate, navigate]}
            - {name: sample, subtasks: [manipulate, handle_sample]}
    Rover-2:
      repeat: true
      goals:
        - name: survey
          tasks:
            - {name: scan, subtasks: [navigate, manipulate]}
    Driller:
      repeat: true
      goals:
        - name: core
          tasks:
            - {name: drill, subtasks: [manipulate, manipulate]}
            - {name: stow, subtasks: [handle_sample]}
assistance:
  duration:
    crew: {distribution: lognormal, mean_minutes: 25, sd_minutes: 15}
    ground: {distribution: exponential, mean_minutes: 15}
  idle_cost_per_hour: 2.0
light_time:
  one_way_seconds: 1.3     # Earth-Moon: the delay barely changes
policies:
  - name: random
  - name: uninformed_static
  - name: informed_static
  - name: linucb_hybrid
    alpha: 1.0
  - name: klempucb
runs: 40
seed: 2018
