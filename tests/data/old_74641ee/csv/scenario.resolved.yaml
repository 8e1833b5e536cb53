name: tiny
description: ''
clock: {tick_minutes: 5.0, hours_per_day: 24.66, days_per_year: 668.6, start_day: 0.0,
  duration_days: 0.1}
actors:
- {name: Hab-1, kind: crew, initial_location: null, transitions: null, phase_hours: null}
- {name: Hab-2, kind: crew, initial_location: null, transitions: null, phase_hours: null}
- {name: Earth-1, kind: ground, initial_location: null, transitions: null, phase_hours: null}
- {name: Earth-2, kind: ground, initial_location: null, transitions: null, phase_hours: null}
subtasks:
- {name: navigate, duration_minutes: 30.0, failure_probability: 0.2}
- {name: manipulate, duration_minutes: 30.0, failure_probability: 0.2}
crew:
  transitions:
    sleeping: {sleeping: 0.99, habitat: 0.01, eva: 0.0}
    habitat: {sleeping: 0.01, habitat: 0.98, eva: 0.01}
    eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}
  initial_location: habitat
  transition_prior: null
ground: {on_duty_hours: 8.0, off_duty_hours: 12.0}
humans: {meal_mean_hours: 3.0, stress_mean_hours: 4.0, stress_decay_per_tick: 0.1,
  stress_per_change: 1.0, proficiency_start: 1.0, proficiency_step: 0.1, proficiency_cap: null}
failures:
  mode: periodic
  every_ticks: 3
  robots: [Robot-1]
rewards:
  population_seed: 1
  crew_successes: [1, 10]
  ground_successes: [5, 10]
  failures: [1, 10]
  cost: [1.0, 10.0]
  asleep_penalty: 100.0
  eva_penalty: 10.0
  noise_sd: 0.0
context:
  shared: [season, light]
  actor: [time_awake, time_in_location, time_since_food, stress]
policies:
- {name: random, label: null}
- {name: informed_static, label: null}
- {name: linucb_hybrid, label: null}
runs: 3
seed: 11
output: {dir: null, compress: false, format: csv, trace_run: 0}
analysis: {crossover_policy: linucb_hybrid, crossover_reference: informed_static,
  z: 5.0}
executor: {dask: null}
sweep: null
tasks: null
assistance: null
light_time: null
drift: null
schedule: null
