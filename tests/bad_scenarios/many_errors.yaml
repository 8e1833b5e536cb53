name: many_errors
actors:
  crew:
    - Hab-1
    - {name: Hab-2, initial_location: garage}
  ground: [Earth-1]
runs: 0
seed: abc
clock:
  tick_minutes: -5
