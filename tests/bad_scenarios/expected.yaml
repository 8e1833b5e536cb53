# Each broken scenario in this folder -> the substrings its error output must
# contain (whole lines: `FILE:LINE: field.path: what was wrong (what was expected)`).
# `mission-sim validate FILE` must exit 2 with these on stderr and no traceback.
unknown_key.yaml:
  - "unknown_key.yaml:6: clock.duraton_days: unknown key 'duraton_days' (did you mean 'duration_days'?)"
unknown_top_key.yaml:
  - "unknown_top_key.yaml:3: polices: unknown key 'polices' (did you mean 'policies'?)"
wrong_type.yaml:
  - "wrong_type.yaml:4: clock.tick_minutes: got 'five' (expected a finite number >= 0.1 and <= 1440)"
negative_runs.yaml:
  - "negative_runs.yaml:3: runs: got -3 (expected a whole number >= 1 and <= 1000000)"
zero_every_ticks.yaml:
  - "zero_every_ticks.yaml:5: failures.every_ticks: got 0 (expected a whole number >= 1 and <= 10000000)"
negative_crew.yaml:
  - "negative_crew.yaml:3: actors.crew: got -1 (expected a count >= 0 or a list of names, at most 1000)"
row_sum.yaml:
  - "row_sum.yaml:6: crew.transitions.habitat: row 'habitat' sums to 0.95 (expected 1 within tolerance 1e-06)"
probability_range.yaml:
  - "probability_range.yaml:5: subtasks[0].failure_probability: got 1.5 (expected a finite number >= 0 and <= 1)"
negative_probability.yaml:
  - "negative_probability.yaml:6: actors.crew[0].transitions.sleeping.sleeping: got 1.1 (expected a number <= 1)"
  - "negative_probability.yaml:6: actors.crew[0].transitions.sleeping.habitat: got -0.1 (expected a number >= 0)"
duplicate_actor.yaml:
  - "duplicate_actor.yaml:4: actors.ground[1]: actor name 'Hab-1' is used twice (expected unique actor names)"
actor_list_duplicate.yaml:
  - "actor_list_duplicate.yaml:5: actors[2]: actor name 'A' is used twice (expected unique actor names)"
unknown_policy.yaml:
  - "unknown_policy.yaml:5: policies[1].name: unknown policy 'linucb_hybird' (did you mean 'linucb_hybrid'? known: "
  - "informed_static"
  - "uninformed_static"
bad_policy_param.yaml:
  - "bad_policy_param.yaml:6: policies[1].alpah: policy 'linucb_hybrid' takes no parameter 'alpah' (did you mean 'alpha'? it takes: alpha"
duplicate_policy.yaml:
  - "duplicate_policy.yaml:3: policies[2]: policy 'random' appears twice (expected a distinct 'label' for each repeat)"
empty_actors.yaml:
  - "empty_actors.yaml:2: actors: no actors (expected at least one crew member or ground controller)"
bad_sweep_path.yaml:
  - "bad_sweep_path.yaml:5: sweep.grid.humans.meal_hours: names no field: humans has no 'meal_hours' (did you mean 'humans.meal_mean_hours'?)"
sweep_bad_value.yaml:
  - "sweep_bad_value.yaml:5: sweep.grid.clock.duration_days: value -1: clock.duration_days: got -1 (expected a finite number > 0 and <= 100000)"
sweep_empty_cell.yaml:
  - "sweep_empty_cell.yaml:4: sweep.grid: cell crew=0__ground=0: actors: no actors (expected at least one crew member or ground controller)"
yaml_syntax.yaml:
  - "yaml_syntax.yaml:3:5: YAML syntax error: expected ',' or '}', but got ':' (while parsing a flow mapping, which starts on line 2)"
empty.yaml:
  - "empty.yaml: file is empty (expected a scenario mapping"
python_tag.yaml:
  - "python_tag.yaml:3: runs: YAML tag '!!python/object/apply:os.system' is not allowed (expected plain YAML"
custom_tag.yaml:
  - "custom_tag.yaml:2: actors: YAML tag '!include' is not allowed"
duplicate_key.yaml:
  - "duplicate_key.yaml:5: runs: key 'runs' appears twice (expected once; first on line 3)"
unknown_actor_kind.yaml:
  - "unknown_actor_kind.yaml:4: actors.grund: unknown actor kind 'grund' (did you mean 'ground'? expected 'crew' and/or 'ground')"
ground_with_transitions.yaml:
  - "ground_with_transitions.yaml:7: actors.ground[1].phase_hours: got -2 (expected a number >= 0)"
missing_name.yaml:
  - "missing_name.yaml:1: name: missing (this field is required)"
zero_subtasks.yaml:
  - "zero_subtasks.yaml:3: subtasks: got 0 (expected a number of subtask types from 1 to 1000, or a list of names)"
top_level_list.yaml:
  - "top_level_list.yaml:1: got a list (expected a mapping of fields"
transition_unknown_row.yaml:
  - "transition_unknown_row.yaml:8: crew.transitions.garage: unknown location 'garage' (expected rows sleeping, habitat, eva)"
bad_robots.yaml:
  - "bad_robots.yaml:4: failures.every_ticks: got 2.5 (expected a whole number >= 1 and <= 10000000)"
  - "bad_robots.yaml:5: failures.robots: no robots (expected at least one robot name)"
many_errors.yaml:
  - "many_errors.yaml:5: actors.crew[1].initial_location: got 'garage' (expected one of 'sleeping', 'habitat' or 'eva')"
  - "many_errors.yaml:7: runs: got 0 (expected a whole number >= 1 and <= 1000000)"
  - "many_errors.yaml:8: seed: got 'abc' (expected a whole number >= 0 and <= 2**63 - 1)"
  - "many_errors.yaml:10: clock.tick_minutes: got -5 (expected a finite number >= 0.1 and <= 1440)"
sweep_design_unknown.yaml:
  - "sweep_design_unknown.yaml:4: sweep.design: got 'random' (expected one of 'grid', 'list', 'lhs' or 'sobol')"
sweep_list_without_cells.yaml:
  - "sweep_list_without_cells.yaml:3: sweep.cells: missing: design 'list' needs it (expected a list of mappings, field.path: value, one a cell)"
  - "sweep_list_without_cells.yaml:5: sweep.grid: not used by design 'list' (expected it only with designs grid, lhs and sobol)"
sweep_list_bad_cell.yaml:
  - "sweep_list_bad_cell.yaml:7: sweep.cells[1].humans.meal_hours: names no field: humans has no 'meal_hours' (did you mean 'humans.meal_mean_hours'?)"
  - "sweep_list_bad_cell.yaml:8: sweep.cells[2].clock.duration_days: value -1: clock.duration_days: got -1 (expected a finite number > 0 and <= 100000)"
sweep_range_order.yaml:
  - "sweep_range_order.yaml:7: sweep.ranges.humans.proficiency_step: got [0.1, 0.01] (expected low < high)"
  - "sweep_range_order.yaml:8: sweep.ranges.humans.proficiency_cap: got low 0 with log: true (expected low > 0: a logarithmic range cannot reach 0 or below; use log: false, or a small positive low)"
  - "sweep_range_order.yaml:9: sweep.ranges.rewards.noise_sd: got [0.1] (expected [low, high], two numbers, or {low: L, high: H, log: true})"
sweep_range_values.yaml:
  - "sweep_range_values.yaml:7: sweep.ranges.humans.proficiency_step: value -1: humans.proficiency_step: got -1 (expected a finite number >= 0 and <= 1000000)"
  - "sweep_range_values.yaml:8: sweep.ranges.humans.meal_hours: names no field: humans has no 'meal_hours' (did you mean 'humans.meal_mean_hours'?)"
  - "sweep_range_values.yaml:9: sweep.ranges.actors.crew: got [1.2, 1.8] (expected a range holding a whole number: the field takes whole numbers)"
  - "sweep_range_values.yaml:10: sweep.ranges.runs: this field cannot be swept (expected a model field such as clock.duration_days)"
sweep_sampled_needs.yaml:
  - "sweep_sampled_needs.yaml:3: sweep.ranges: missing: design 'lhs' needs it (expected field.path: [low, high])"
  - "sweep_sampled_needs.yaml:3: sweep.samples: missing: design 'lhs' needs it (expected a count of cells)"
  - "sweep_sampled_needs.yaml:5: sweep.cells: not used by design 'lhs' (expected it only with design list)"
sweep_grid_with_ranges.yaml:
  - "sweep_grid_with_ranges.yaml:6: sweep.ranges: not used by design 'grid' (expected it only with designs lhs and sobol; to sample ranges in each grid cell, set design: lhs or sobol)"
sweep_optimization_sobol.yaml:
  - "sweep_optimization_sobol.yaml:6: sweep.optimization: not used by design 'sobol' (expected it only with design lhs)"
sweep_optimization_unknown.yaml:
  - "sweep_optimization_unknown.yaml:6: sweep.optimization: got 'lloyd' (expected one of 'random-cd')"
sweep_sobol_samples.yaml:
  - "sweep_sobol_samples.yaml:5: sweep.samples: got 20 (expected a power of 2 for design sobol, such as 16 or 32: Sobol points are balanced only in those; lhs takes any number)"
sweep_field_twice.yaml:
  - "sweep_field_twice.yaml:9: sweep.ranges.humans.proficiency_step: also in grid (expected each field in grid or ranges, not both)"
sweep_too_many_samples.yaml:
  - "sweep_too_many_samples.yaml:5: sweep.samples: got 1200 cells (expected at most 1000 cells per sweep)"
stop_bounds.yaml:
  - "stop_bounds.yaml:4: stop.half_width: got 0 (expected a finite number > 0 and <= 1000000000000)"
  - "stop_bounds.yaml:5: stop.min_runs: got 1 (expected a whole number >= 5 and <= 1000000)"
  - "stop_bounds.yaml:6: stop.block: got 0 (expected a whole number >= 1 and <= 1000000)"
  - "stop_bounds.yaml:7: stop.relative:"
sequential_replaced.yaml:
  - "sequential_replaced.yaml:4: analysis.sequential: replaced by the top-level key 'stop', which stops the study (each sweep cell) once the rule is met instead of only reporting where it would have: write 'stop: {half_width: 300, min_runs: 5, block: 1}' (the same fields) and remove this one"
