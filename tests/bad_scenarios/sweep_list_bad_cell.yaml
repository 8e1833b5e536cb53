name: sweep_list_bad_cell
actors: {crew: 1, ground: 1}
sweep:
  design: list
  cells:
    - {humans.proficiency_cap: 2.0}
    - {humans.meal_hours: 2.0}
    - {clock.duration_days: -1}
