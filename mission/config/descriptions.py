"""One line (and a unit) for every field of a scenario file: the JSON Schema's
descriptions (``mission-sim schema``) and docs/scenarios.md come from here.

Keyed by model (the schema's ``$defs`` name; ``Scenario`` for the top level) and
field. tests/test_schema_docs.py fails when a field has no description.
"""

from __future__ import annotations

DESCRIPTIONS: dict[str, dict[str, str]] = {
    "Scenario": {
        "name": "the scenario's name (the default result folder is 'results/<name>')",
        "description": "free text",
        "clock": "the mission clock: tick length, sol length, year, start day, duration",
        "actors": "the actors, in order (the order fixes indices, draws and ties)",
        "subtasks": "the subtask types, in order",
        "crew": "crew members' location chain and start location (every crew actor)",
        "ground": "ground controllers' duty shifts",
        "humans": "meals, stress and proficiency of every human",
        "failures": "when robots fail: study mode (periodic) or task mode, and the robots",
        "rewards": "the hidden reward model: population draw, costs, penalties, noise",
        "context": "the features the policies see",
        "policies": "policies run in every run, each with an optional 'label' and parameters",
        "runs": "Monte Carlo runs of the study",
        "seed": "the study's seed",
        "output": "where and how results are written",
        "analysis": "the crossover statistic: which two policies, how many standard errors",
        "executor": "refused: a scenario cannot choose where it runs (use --scheduler)",
        "sweep": "a factorial grid of studies",
        "tasks": "task mode's plans (required when 'failures.mode' is 'tasks')",
        "assistance": "help durations (task mode)",
        "light_time": "signal delay to ground controllers (task mode)",
        "drift": "drifting reward weights (both modes)",
        "schedule": "daily timeline for crew (both modes)",
        "world_processes": "SimPy processes of your own (@world_process in a file given to --import), each with an optional 'label' and its parameters (both modes)",
    },
    "ActorSpec": {
        "name": "a name (letters, digits, '_', '.', '-'; starts with a letter or '_')",
        "kind": "'crew' or 'ground'",
        "initial_location": "crew only: overrides 'crew.initial_location'",
        "transitions": "crew only: overrides 'crew.transitions' (same shape)",
        "phase_hours": "ground only: position in the duty cycle at t = 0; 'null' draws it",
    },
    "Analysis": {
        "crossover_policy": "the policy whose crossover is measured",
        "crossover_reference": "the policy it is compared with",
        "z": "half-width of the crossover's bands, in standard errors",
    },
    "Assistance": {
        "duration": "help times by actor kind (crew, ground), for every subtask type",
        "by_subtask": "per subtask type, 'crew' and 'ground' help times replacing 'duration' (a kind left out takes the defaults above, not 'duration''s)",
        "idle_cost_per_hour": "cost per hour of the robot's expected idle time",
    },
    "Clock": {
        "tick_minutes": "minutes per tick",
        "hours_per_day": "length of a day, a Mars sol",
        "days_per_year": "length of a year (Mars)",
        "start_day": "day of the year at t = 0 (shifts season and light)",
        "duration_days": "length of the mission",
    },
    "Context": {
        "shared": "shared features the policy sees ('season' = e_s, 'light' = e_l)",
        "actor": "actor features the policy sees",
    },
    "Crew": {
        "transitions": "rows must sum to 1 (within 1e-6); every entry in [0, 1]",
        "initial_location": "where crew are at t = 0",
        "transition_prior": "robustness: draw each crew member's table per run (below)",
    },
    "Drift": {
        "sd_per_sol": "standard deviation of the random walk per sol",
        "step_hours": "hours between steps of the walk",
        "steps": "step changes",
    },
    "DriftStep": {
        "sol": "the sol at whose start the change happens",
        "actor": "the actor it changes",
        "change": "'scale' or 'redraw'",
        "scale": "factor of a 'scale' change",
    },
    "Executor": {
        "dask": "kept so that old files read; a scheduler is chosen with '--scheduler' only",
    },
    "Failures": {
        "mode": "'periodic' (study mode) or 'tasks' (task mode)",
        "every_ticks": "study mode: ticks between failures of a robot",
        "robots": "the robots, in order",
    },
    "GoalSpec": {
        "name": "goal name",
        "tasks": "the goal's tasks, in order",
    },
    "Ground": {
        "on_duty_hours": "length of a shift on duty",
        "off_duty_hours": "length of the break between shifts",
    },
    "HelpTime": {
        "distribution": "'fixed', 'exponential' or 'lognormal'",
        "mean_minutes": "mean help duration",
        "sd_minutes": "lognormal only: standard deviation ('null': half the mean)",
    },
    "Humans": {
        "meal_mean_hours": "mean gap between meals",
        "stress_mean_hours": "mean gap between stress events",
        "stress_decay_per_tick": "stress lost per tick",
        "stress_per_change": "stress added at each change or stress event",
        "proficiency_start": "every proficiency at the start of a run",
        "proficiency_step": "proficiency gained per assignment",
        "proficiency_cap": "upper limit of proficiency ('null': none)",
    },
    "KindHelpTimes": {
        "crew": "help time of a crew member",
        "ground": "help time of a ground controller",
    },
    "LightTime": {
        "enabled": "whether the delay applies",
        "synodic_period_days": "Earth days between oppositions",
        "phase_days": "days since opposition at t = 0",
        "earth_radius_au": "Earth's orbit radius 'r_e'",
        "mars_radius_au": "Mars's orbit radius 'r_m'",
    },
    "Output": {
        "dir": "result folder below the current one ('null': 'results/<name>'; '--out' overrides)",
        "compress": "write 'ledger.csv.gz' instead of 'ledger.csv'",
        "format": "ledger file format: 'csv' (ledger.csv, the default) or 'parquet' (ledger.parquet, written with pyarrow; --format overrides)",
        "trace_run": "the run whose every actor state is written to 'trace.csv' ('null': none)",
    },
    "Plan": {
        "goals": "the plan as goals -> tasks -> subtask types",
        "queue": "shorthand: subtask types, in order (give 'goals' or 'queue')",
        "repeat": "start over when the plan is done",
    },
    "ProcessSpec": {
        "name": "a registered world process (mission.processes.world_process)",
        "label": "the name its random stream is keyed by (default: the name); required to list a process twice",
    },
    "PolicySpec": {
        "name": "the policy's registry name ('mission-sim policies' lists them)",
        "label": "the name the ledger holds (default: the registry name); lets one policy run twice with different parameters",
    },
    "Rewards": {
        "population_seed": "seed of the population draw",
        "crew_successes": "range of a crew member's success counts",
        "ground_successes": "range of a controller's success counts",
        "failures": "range of failure counts (both kinds)",
        "cost": "range of the fixed cost of a type",
        "asleep_penalty": "cost added when the actor is sleeping or off duty",
        "eva_penalty": "cost added when the actor is on EVA",
        "noise_sd": "standard deviation of the observation noise",
    },
    "Schedule": {
        "timeline": "entries with strictly increasing 'start_hour'",
        "crew": "the crew who follow it ('null': all)",
        "offset_hours": "per crew member, how much later their sol starts",
    },
    "ScheduleEntry": {
        "start_hour": "hour from the start of the sol (below 'clock.hours_per_day')",
        "location": "'sleeping', 'habitat' or 'eva'",
    },
    "SubtaskType": {
        "name": "the type's name",
        "duration_minutes": "task mode: mean duration of a subtask of this type",
        "failure_probability": "task mode: probability that it fails",
    },
    "Sweep": {
        "grid": "dotted field path -> list of values",
    },
    "TaskSpec": {
        "name": "task name",
        "subtasks": "subtask types, in order",
    },
    "Tasks": {
        "plans": "a plan per robot name",
        "default": "the plan of every robot without one (same fields as a plan)",
        "duration_distribution": "'fixed', 'exponential' or 'lognormal'",
        "duration_cv": "coefficient of variation of a lognormal duration",
    },
    "TransitionPrior": {
        "concentration": "Dirichlet concentration 'kappa'",
    },
}

#: the unit of each number field (shown after its description and in docs/scenarios.md)
UNITS: dict[str, dict[str, str]] = {
    "Scenario": {"runs": "runs", "seed": "integer seed"},
    "ActorSpec": {"phase_hours": "hours"},
    "Analysis": {"z": "standard errors"},
    "Assistance": {"idle_cost_per_hour": "reward units per hour"},
    "Clock": {
        "tick_minutes": "minutes",
        "hours_per_day": "hours",
        "days_per_year": "days",
        "start_day": "days",
        "duration_days": "days (sols)",
    },
    "Crew": {"transitions": "probability per tick"},
    "Drift": {"sd_per_sol": "weight units per sol", "step_hours": "hours"},
    "DriftStep": {"sol": "sols", "scale": "factor"},
    "Failures": {"every_ticks": "ticks"},
    "Ground": {"on_duty_hours": "hours", "off_duty_hours": "hours"},
    "HelpTime": {"mean_minutes": "minutes", "sd_minutes": "minutes"},
    "Humans": {
        "meal_mean_hours": "hours",
        "stress_mean_hours": "hours",
        "stress_decay_per_tick": "stress units per tick",
        "stress_per_change": "stress units",
        "proficiency_start": "factor",
        "proficiency_step": "factor per assignment",
        "proficiency_cap": "factor",
    },
    "LightTime": {
        "synodic_period_days": "Earth days",
        "phase_days": "Earth days",
        "earth_radius_au": "AU",
        "mars_radius_au": "AU",
    },
    "Output": {"trace_run": "run index"},
    "Rewards": {
        "population_seed": "integer seed",
        "crew_successes": "counts [low, high]",
        "ground_successes": "counts [low, high]",
        "failures": "counts [low, high]",
        "cost": "cost units [low, high]",
        "asleep_penalty": "cost units",
        "eva_penalty": "cost units",
        "noise_sd": "reward units",
    },
    "Schedule": {"offset_hours": "hours"},
    "ScheduleEntry": {"start_hour": "hours"},
    "SubtaskType": {"duration_minutes": "minutes", "failure_probability": "probability"},
    "Tasks": {"duration_cv": "ratio"},
    "TransitionPrior": {"concentration": "Dirichlet concentration"},
}
