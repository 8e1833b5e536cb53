"""The ``Scenario``: every block of a study in one frozen, validated model, and
the validation of a plain mapping into it (its sweep grid's paths and values
included), each problem reported at its own field.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
import math
from types import UnionType
from typing import Annotated, Any, Union, get_args, get_origin

from pydantic import Field, PrivateAttr, ValidationError, field_validator, model_validator

from mission.config.core import Clock, Context, Failures, Rewards, SubtaskType
from mission.config.humans import (
    ActorSpec,
    Crew,
    Ground,
    Humans,
    actors_with_origins,
    expand_actors,
)
from mission.config.options import (
    Assistance,
    Drift,
    LightTime,
    ProcessSpec,
    Schedule,
    Tasks,
    check_options,
)
from mission.config.paths import dotted as dotted_path
from mission.config.paths import first_model, set_path
from mission.config.policy_specs import PolicySpec, default_policies, prior_problem
from mission.config.problems import Problem, ScenarioError, dedupe, problems_from_error
from mission.config.settings import Analysis, Executor, Output, StopRule, Sweep
from mission.config.strict import (
    LEDGER_ROW_BYTES,
    MAX_ACTORS,
    MAX_LEDGER_BYTES,
    MAX_POLICIES,
    MAX_RUNS,
    MAX_SUBTASKS,
    FieldIssues,
    Name,
    Seed,
    Strict,
    bounded_int,
    described,
    number_hint,
    refuse_repeats,
)
from mission.config.yaml_reader import dump_yaml


class Scenario(Strict):
    """A complete, validated scenario. Build with ``load_scenario`` or ``Scenario.from_dict``."""

    name: Name = described("the scenario's name (the default result folder is 'results/<name>')")
    description: str = described("free text", default="")
    clock: Clock = described(
        "the mission clock: tick length, sol length, year, start day, duration",
        default_factory=Clock,
    )
    actors: Annotated[list[ActorSpec], Field(max_length=MAX_ACTORS)] = described(
        "the actors, in order (the order fixes indices, draws and ties)"
    )
    subtasks: Annotated[list[SubtaskType], Field(max_length=MAX_SUBTASKS)] = described(
        "the subtask types, in order",
        default_factory=lambda: [
            SubtaskType(name=n) for n in ("navigate", "manipulate", "handle_sample")
        ],
    )
    crew: Crew = described(
        "crew members' location chain and start location (every crew actor)", default_factory=Crew
    )
    ground: Ground = described("ground controllers' duty shifts", default_factory=Ground)
    humans: Humans = described(
        "meals, stress and proficiency of every human", default_factory=Humans
    )
    failures: Failures = described(
        "when robots fail: study mode (periodic) or task mode, and the robots",
        default_factory=Failures,
    )
    rewards: Rewards = described(
        "the hidden reward model: population draw, costs, penalties, noise", default_factory=Rewards
    )
    context: Context = described("the features the policies see", default_factory=Context)
    policies: Annotated[list[PolicySpec], Field(max_length=MAX_POLICIES)] = described(
        "policies run in every run, each with an optional 'label' and parameters",
        default_factory=default_policies,
    )
    runs: bounded_int(1, MAX_RUNS) = described(
        "Monte Carlo runs of the study", default=20, unit="runs"
    )
    seed: Seed = described("the study's seed", default=2018, unit="integer seed")
    output: Output = described("where and how results are written", default_factory=Output)
    analysis: Analysis = described(
        "the crossover statistic: which two policies, how many standard errors",
        default_factory=Analysis,
    )
    stop: StopRule | None = described(
        "stop the study (a sweep: each cell) after the first look, in run order, at which "
        "every paired difference of the primary metric from the reference has a 95% "
        "confidence-sequence half-width <= half_width ('null': run all the runs)",
        default=None,
    )
    executor: Executor = described(
        "refused: a scenario cannot choose where it runs (use --scheduler)",
        default_factory=Executor,
    )
    sweep: Sweep | None = described(
        "cells, each a study: a factorial grid, a list, or sampled ranges", default=None
    )
    # beyond the study (mission.config.options): each absent by default, the study's model
    tasks: Tasks | None = described(
        "task mode's plans (required when 'failures.mode' is 'tasks')", default=None
    )
    assistance: Assistance | None = described("help durations (task mode)", default=None)
    light_time: LightTime | None = described(
        "signal delay to ground controllers (task mode)", default=None
    )
    drift: Drift | None = described("drifting reward weights (both modes)", default=None)
    schedule: Schedule | None = described("daily timeline for crew (both modes)", default=None)
    world_processes: Annotated[list[ProcessSpec], Field(max_length=MAX_POLICIES)] = described(
        "SimPy processes of your own (@world_process in a file given to --import), "
        "each with an optional 'label' and its parameters (both modes)",
        default_factory=list,
    )

    #: the mapping this scenario was validated from (sweeps edit it per cell)
    _source: dict = PrivateAttr(default_factory=dict)

    @field_validator("actors", mode="before")
    @classmethod
    def _expand_actors(cls, v: Any) -> Any:
        return expand_actors(v)

    @field_validator("subtasks", mode="before")
    @classmethod
    def _expand_subtasks(cls, v: Any) -> Any:
        if isinstance(v, bool):
            return v
        if isinstance(v, int):
            if not 0 < v <= MAX_SUBTASKS:
                raise ValueError(
                    f"got {v} (expected a number of subtask types from 1 to {MAX_SUBTASKS}, "
                    "or a list of names)"
                )
            return [{"name": f"type-{i + 1}"} for i in range(v)]
        if isinstance(v, list):
            return [{"name": s} if isinstance(s, str) else s for s in v]
        hint = number_hint(v, whole=True)
        if hint:
            raise ValueError(
                f"got {v!r} (expected a number of subtask types from 1 to {MAX_SUBTASKS}, "
                f"or a list of names{hint})"
            )
        return v

    @field_validator("policies", "world_processes", mode="before")
    @classmethod
    def _names_alone(cls, v: Any) -> Any:
        # `policies: [random, informed_static]` is shorthand for `- name: random`, ...
        if isinstance(v, list):
            return [{"name": p} if isinstance(p, str) else p for p in v]
        return v

    @field_validator("world_processes")
    @classmethod
    def _unique_processes(cls, v: list[ProcessSpec]) -> list[ProcessSpec]:
        refuse_repeats(
            [p.display for p in v],
            "world process {!r} appears twice (expected a distinct 'label' for each repeat)",
        )
        return v

    @field_validator("actors")
    @classmethod
    def _unique_actors(cls, v: list[ActorSpec]) -> list[ActorSpec]:
        if not v:
            raise ValueError("no actors (expected at least one crew member or ground controller)")
        refuse_repeats(
            [a.name for a in v], "actor name {!r} is used twice (expected unique actor names)"
        )
        return v

    @field_validator("subtasks")
    @classmethod
    def _unique_subtasks(cls, v: list[SubtaskType]) -> list[SubtaskType]:
        if not v:
            raise ValueError("no subtask types (expected at least one)")
        refuse_repeats(
            [sub.name for sub in v], "subtask type {!r} is listed twice (expected unique names)"
        )
        return v

    @field_validator("policies")
    @classmethod
    def _unique_labels(cls, v: list[PolicySpec]) -> list[PolicySpec]:
        if not v:
            raise ValueError("no policies (expected at least one)")
        refuse_repeats(
            [p.display for p in v],
            "policy {!r} appears twice (expected a distinct 'label' for each repeat)",
        )
        return v

    @model_validator(mode="after")
    def _options(self) -> Scenario:
        check_options(self)
        return self

    @model_validator(mode="after")
    def _crossover_policies(self) -> Scenario:
        # The defaults name policies a scenario need not run (the analysis then skips
        # the crossover), and a resolved file repeats them: only another name must be
        # one of this scenario's labels.
        labels = self.policy_labels
        fields = Analysis.model_fields
        issues = [
            (
                ("analysis", key),
                f"got {getattr(self.analysis, key)!r} (expected the label of one of "
                f"this scenario's policies: {', '.join(labels)})",
            )
            for key in ("crossover_policy", "crossover_reference")
            if getattr(self.analysis, key) not in (*labels, fields[key].default)
        ]
        if issues:
            raise FieldIssues(issues)
        return self

    @model_validator(mode="after")
    def _primary_metric(self) -> Scenario:
        if self.analysis.primary == "tasks_completed" and self.failures.mode != "tasks":
            raise FieldIssues(
                [
                    (
                        ("analysis", "primary"),
                        "got 'tasks_completed' in study mode (expected regret or reward: "
                        "tasks are counted in task mode only, failures.mode: tasks)",
                    )
                ]
            )
        return self

    @model_validator(mode="after")
    def _runs_only(self) -> Scenario:
        if self.output.keep != "runs":
            return self
        issues = []
        if self.failures.mode == "tasks":
            # task mode's per-run outcomes (idle hours, Earth share) and tasks.csv are
            # read from the per-event ledger
            issues.append(
                (
                    ("output", "keep"),
                    "got 'runs' in task mode (expected 'events': task mode's outcomes are "
                    "read from the per-event ledger; output.keep: runs is for study mode, "
                    "failures.mode: periodic)",
                )
            )
        if self.output.format != "csv" or self.output.compress:
            what = "output.format: parquet" if self.output.format != "csv" else "output.compress"
            issues.append(
                (
                    ("output", "keep"),
                    f"got 'runs' with {what} (expected the default CSV: both choose how the "
                    "per-event ledger is written, and output.keep: runs writes none)",
                )
            )
        if issues:
            raise FieldIssues(issues)
        return self

    @model_validator(mode="after")
    def _priors(self) -> Scenario:
        issues = []
        for i, policy in enumerate(self.policies):
            prior = policy.params.get("prior")
            paths = [prior] if isinstance(prior, str) else prior
            if not isinstance(paths, list):
                continue  # None, or a type the declarations already refused
            for j, p in enumerate(paths):
                why = prior_problem(str(p), self)
                if why is not None:
                    where = ("policies", i, "prior") + ((j,) if isinstance(prior, list) else ())
                    issues.append((where, f"got {str(p)!r}: {why}"))
        if issues:
            raise FieldIssues(issues)
        return self

    @model_validator(mode="after")
    def _output_size(self) -> Scenario:
        rows = self.runs * len(self.policies) * events_per_run_bound(self)
        size = rows * LEDGER_ROW_BYTES
        if size > MAX_LEDGER_BYTES:
            raise FieldIssues(
                [
                    (
                        ("runs",),
                        f"got {self.runs} runs: the ledger would hold about {rows:.3g} rows, "
                        f"{size / 1e12:.3g} TB (expected at most {MAX_LEDGER_BYTES / 1e12:g} TB:"
                        " fewer runs, policies, robots or a shorter mission)",
                    )
                ]
            )
        return self

    # -- derived views -----------------------------------------------------------------
    @property
    def actor_names(self) -> tuple[str, ...]:
        return tuple(a.name for a in self.actors)

    @property
    def subtask_names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.subtasks)

    @property
    def policy_labels(self) -> tuple[str, ...]:
        return tuple(p.display for p in self.policies)

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "<scenario>") -> Scenario:
        """Validate a plain mapping; raise ScenarioError listing every problem."""
        return validate_data(data, source, lines={})

    @property
    def source_data(self) -> dict[str, Any]:
        """The mapping this scenario was validated from (a sweep's top-level file as written)."""
        return self._source

    def resolved(self) -> dict[str, Any]:
        """Every field with defaults filled in: the file that repeats this run exactly."""
        return self.model_dump(mode="json", exclude_none=False)

    def resolved_yaml(self) -> str:
        return dump_yaml(self.resolved())

    def fingerprint(self) -> str:
        """Hash of the resolved scenario: a changed field changes it.

        A field added in a later version is left out while it holds its default, so a
        study folder made before the field existed still resumes (its fingerprint is
        the same as before).
        """
        resolved = self.resolved()
        # when to stop changes no run: a study resumes under a looser or tighter rule
        resolved.pop("stop", None)
        for path, default in FIELDS_ADDED_LATER:
            *parents, last = path
            block = resolved
            for key in parents:
                block = block.get(key) or {}
            if block.get(last, default) == default:
                block.pop(last, None)
        text = json.dumps(resolved, sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


#: (key path, default) of every field added after studies were first saved
FIELDS_ADDED_LATER: tuple[tuple[tuple[str, ...], Any], ...] = (
    (("output", "format"), "csv"),
    (("analysis", "min_runs_per_event"), None),
    (("analysis", "primary"), None),
    (("clock", "duration_hours"), None),
    (("clock", "crew_day_hours"), None),
    (("light_time", "one_way_seconds"), None),
    # the behaviour of the versions before the field (a folder they wrote resumes with
    # it: mission.config.loading.load_saved_scenario); on_completion is new
    (("assistance", "feedback"), "immediate"),
    (("analysis", "sequential"), None),
    (("output", "keep"), "events"),
    (("sweep", "design"), "grid"),
    (("sweep", "cells"), None),
    (("sweep", "ranges"), None),
    (("sweep", "samples"), None),
    (("sweep", "optimization"), None),
)


def events_per_run_bound(s: Scenario) -> float:
    """An upper estimate of one run's assignment events (per policy).

    Study mode: one per robot every ``every_ticks`` ticks. Task mode: at most one
    per subtask a robot can do in the mission (mission minutes / the shortest mean
    subtask duration, x 4 for the spread of the duration draws).
    """
    ticks = s.clock.duration_ticks
    robots = len(s.failures.robots)
    if s.failures.mode == "tasks":
        shortest = min(sub.duration_minutes for sub in s.subtasks)
        return robots * 4 * ticks * s.clock.tick_minutes / shortest
    return robots * (ticks // s.failures.every_ticks + 1)


def validate_data(data: dict[str, Any], source: str, lines: dict) -> Scenario:
    """``data`` as a ``Scenario``, or ``ScenarioError`` with every problem of it.

    ``source`` names the file in each problem and ``lines`` maps key paths to their
    lines (empty for a mapping that came from no file).
    """
    problems: list[Problem] = []
    try:
        origins = actors_with_origins(data.get("actors"))[1] if isinstance(data, dict) else []
    except FieldIssues:
        origins = []
    scenario = None
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        for err in exc.errors():
            problems.extend(problems_from_error(Scenario, err, source, lines, origins))
    sweep = data.get("sweep") if isinstance(data, dict) else None
    if isinstance(sweep, dict):
        problems.extend(_check_sweep(data, sweep, source, lines, scenario is not None))
    if problems:
        raise ScenarioError(dedupe(problems))
    assert scenario is not None
    scenario._source = copy.deepcopy(data)
    return scenario


def _path_problem(dotted: str) -> str | None:
    """Why a dotted path names no scenario field, or None if it names one."""
    parts = dotted.split(".")
    if parts[0] == "actors" and len(parts) == 2 and parts[1] in ("crew", "ground"):
        return None
    model: Any = Scenario
    for i, part in enumerate(parts):
        fields = getattr(model, "model_fields", None) or {}
        if part not in fields:
            owner = ".".join(parts[:i]) or "a scenario"
            near = difflib.get_close_matches(part, list(fields), n=1)
            if near:
                hint = "did you mean " + repr(".".join([*parts[:i], near[0]])) + "?"
            else:
                hint = f"{owner} fields: {', '.join(fields)}" if fields else "it has no fields"
            return f"names no field: {owner} has no {part!r} ({hint})"
        if i < len(parts) - 1:
            ann = fields[part].annotation
            if getattr(ann, "__origin__", None) is dict:
                return None  # a key inside a table (crew.transitions.habitat.eva)
            model = first_model(ann)
            if model is None:
                return f"names no field: {'.'.join(parts[: i + 1])} has no sub-fields"
    return None


def _check_sweep(
    data: dict, sweep: dict, source: str, lines: dict, check_values: bool
) -> list[Problem]:
    """Problems of the fields a sweep names (grid, cells, ranges): each must name a
    model field, and each value (a range's two ends) must make a valid scenario."""
    problems = []
    grid = sweep.get("grid")
    if isinstance(grid, dict):
        for dotted, values in grid.items():
            problems.extend(
                _check_sweep_path(data, str(dotted), values, source, lines, check_values)
            )
    cells = sweep.get("cells")
    if isinstance(cells, list):
        for i, cell in enumerate(cells):
            if not isinstance(cell, dict):
                continue  # the model says what a cell must be
            for dotted, value in cell.items():
                problems.extend(
                    _check_sweep_path(
                        data,
                        str(dotted),
                        [value],
                        source,
                        lines,
                        check_values,
                        ("sweep", "cells", i, str(dotted)),
                    )
                )
    ranges = sweep.get("ranges")
    if isinstance(ranges, dict):
        for dotted, bounds in ranges.items():
            dotted = str(dotted)
            ends = _range_ends(bounds)
            at = ("sweep", "ranges", dotted)
            if ends is not None and field_is_integer(dotted):
                # a whole-number field is sampled at whole numbers: its ends are those
                low, high = math.ceil(ends[0]), math.floor(ends[1])
                if low > high:
                    problems.append(
                        Problem(
                            source,
                            lines.get(at) or lines.get(at[:2]),
                            dotted_path(at),
                            f"got [{ends[0]:g}, {ends[1]:g}] (expected a range holding a whole "
                            "number: the field takes whole numbers)",
                        )
                    )
                    continue
                ends = [low, high]
            problems.extend(_check_sweep_path(data, dotted, ends, source, lines, check_values, at))
    return problems


def _range_ends(bounds: Any) -> list[Any] | None:
    """A range's two ends as written, if they are numbers (the model checks the rest);
    whole-number ends of a range over a whole-number field stay whole."""
    if isinstance(bounds, dict):
        bounds = [bounds.get("low"), bounds.get("high")]
    if not isinstance(bounds, list | tuple) or len(bounds) != 2:
        return None
    if not all(isinstance(b, int | float) and not isinstance(b, bool) for b in bounds):
        return None
    if not all(math.isfinite(b) for b in bounds) or not bounds[0] < bounds[1]:
        return None
    return list(bounds)


def field_is_integer(dotted: str) -> bool:
    """Whether the field at ``dotted`` takes whole numbers only (a sampled range over it
    is rounded): an ``int`` field, or an actor count."""
    parts = dotted.split(".")
    if parts[0] == "actors" and len(parts) == 2:
        return True
    model: Any = Scenario
    ann: Any = None
    for i, part in enumerate(parts):
        fields = getattr(model, "model_fields", None) or {}
        if part not in fields:
            return False
        ann = fields[part].annotation
        if i < len(parts) - 1:
            model = first_model(ann)
            if model is None:
                return False
    return _int_annotation(ann)


def _int_annotation(ann: Any) -> bool:
    if ann is int:
        return True
    if get_origin(ann) is Annotated:
        return _int_annotation(get_args(ann)[0])
    args = [a for a in get_args(ann) if a is not type(None)]
    return get_origin(ann) in (Union, UnionType) and bool(args) and all(map(_int_annotation, args))


def _check_sweep_path(
    data: dict,
    dotted: str,
    values: Any,
    source: str,
    lines: dict,
    check_values: bool = True,
    at: tuple | None = None,
) -> list[Problem]:
    at = at or ("sweep", "grid", dotted)
    line = lines.get(at) or lines.get(at[:-1]) or lines.get(at[:2])
    where = dotted_path(at)
    if dotted.split(".")[0] in ("sweep", "runs", "seed", "output", "executor", "name"):
        return [
            Problem(
                source,
                line,
                where,
                "this field cannot be swept (expected a model field such as clock.duration_days)",
            )
        ]
    why = _path_problem(dotted)
    if why is not None:
        return [Problem(source, line, where, why)]
    if not check_values or not isinstance(values, list):
        return []  # the sweep's own type errors come from the model
    problems = []
    if dotted.startswith("actors.") and not isinstance(data.get("actors"), dict):
        return [
            Problem(
                source,
                line,
                where,
                "sweeping actor counts needs 'actors' as {crew: N, ground: M}",
            )
        ]
    for value in values:
        cell = copy.deepcopy(data)
        cell.pop("sweep", None)
        try:
            set_path(cell, dotted, value)
        except KeyError:
            return [Problem(source, line, where, "its parent in the scenario is not a mapping")]
        try:
            origins = actors_with_origins(cell.get("actors"))[1]
        except FieldIssues:
            origins = []
        try:
            Scenario.model_validate(cell)
        except ValidationError as exc:
            for err in exc.errors():
                for p in problems_from_error(Scenario, err, source, lines, origins):
                    problems.append(
                        Problem(source, line, where, f"value {value!r}: {p.path}: {p.message}")
                    )
    return problems


# --------------------------------------------------------------------------------------
# sweeps
