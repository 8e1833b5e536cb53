"""Scenarios: the YAML an analyst writes, validated into frozen pydantic models.

Every number of the model (``docs/model.md``) is a field here with the
spec's default. ``load_scenario(path)`` reads a file and either returns a
``Scenario`` or raises ``ScenarioError`` carrying *every* problem of the file, each
as ``FILE:LINE: field.path: what was wrong (what was expected)``.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import inspect
import json
import math
import re
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PrivateAttr,
    ValidationError,
    field_validator,
    model_validator,
)

from mission.options import (
    FACTOR_MAX,
    HOURS_MAX,
    MINUTES_MAX,
    Assistance,
    Drift,
    LightTime,
    Name,
    Schedule,
    Tasks,
    bounded,
    bounded_int,
    check_name,
    check_options,
)

CREW_LOCATIONS = ("sleeping", "habitat", "eva")
GROUND_LOCATIONS = ("on_duty", "off_duty")
SHARED_FEATURES = ("season", "light")
#: features the hidden reward model is built on (model-spec section 5), in order
REWARD_ACTOR_FEATURES = ("time_awake", "time_in_location", "time_since_food", "stress")
#: features a policy's context may use (model-spec section 3: context specification
#: is an experiment, not a code change)
POLICY_ACTOR_FEATURES = (
    *REWARD_ACTOR_FEATURES,
    "proficiency",
    "loc_sleeping",
    "loc_habitat",
    "loc_eva",
    "loc_on_duty",
    "loc_off_duty",
    "asleep",
    "is_crew",
)
ROW_SUM_TOLERANCE = 1e-6


class FieldIssues(ValueError):
    """A validator's problems, each at a sub-path of the field it checks.

    pydantic would report a validator's ``ValueError`` once, at the field; carrying
    ``(subpath, message)`` pairs lets every problem be reported at its own line.
    """

    def __init__(self, issues: list[tuple[tuple, str]]):
        self.issues = list(issues)
        super().__init__("; ".join(msg for _, msg in self.issues))


def _refuse_repeats(names: list[str], message: str) -> None:
    """FieldIssues at every list position whose name appeared earlier in the list."""
    seen: set[str] = set()
    issues = []
    for i, name in enumerate(names):
        if name in seen:
            issues.append(((i,), message.format(name)))
        seen.add(name)
    if issues:
        raise FieldIssues(issues)


DEFAULT_TRANSITIONS = {
    "sleeping": {"sleeping": 0.99, "habitat": 0.01, "eva": 0.0},
    "habitat": {"sleeping": 0.01, "habitat": 0.98, "eva": 0.01},
    "eva": {"sleeping": 0.0, "habitat": 0.03, "eva": 0.97},
}

# Bounds of every number (docs/model.md "Bounds"): physical limits far beyond any
# mission studied, chosen so that every loop of a run (ticks, events, actors,
# subtask types, policies) has a finite, small count.
PositiveFloat = bounded(0.0, FACTOR_MAX, lo_open=True)
NonNegativeFloat = bounded(0.0, FACTOR_MAX)
Probability = bounded(0.0, 1.0)
#: a human's mean time between meals or stress events, a shift: at least 36 seconds
#: (events per run stay bounded); a huge mean means never (tests switch meals off so)
HUMAN_HOURS_MAX = 1e12
HumanHours = bounded(0.01, HUMAN_HOURS_MAX)
PositiveInt = Annotated[int, Field(gt=0)]
#: seeds: numpy's SeedSequence takes non-negative integers; below 2^63 a seed also
#: fits the int64 column a ledger or manifest is read back into
SEED_MAX = 2**63 - 1
Seed = bounded_int(0, SEED_MAX)

#: at most this many ticks per run (a 7-sol study at 5-minute ticks has 2,071)
MAX_TICKS = 10_000_000
MAX_ACTORS = 1_000
MAX_SUBTASKS = 1_000
MAX_ROBOTS = 1_000
MAX_POLICIES = 100
MAX_RUNS = 1_000_000
MAX_CELLS = 1_000
#: the largest ledger a study may plan (estimated: rows x bytes per row)
MAX_LEDGER_BYTES = 10**12
#: bytes of one ledger row with the default columns (measured: 234 for mars_sol;
#: task mode adds six columns, about 60 more): an estimate, not a promise
LEDGER_ROW_BYTES = 250


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Clock(Strict):
    """Time (model-spec section 2)."""

    # a tick: from 6 seconds to a day
    tick_minutes: bounded(0.1, 1440.0) = 5.0
    # a day: an hour to a year (Venus's is 2,802 hours)
    hours_per_day: bounded(1.0, HOURS_MAX) = 24.66
    days_per_year: bounded(1.0, 100_000.0) = 668.6
    start_day: bounded(0.0, 1_000_000.0) = 0.0
    duration_days: bounded(0.0, 100_000.0, lo_open=True) = 7.0

    @model_validator(mode="after")
    def _ticks(self) -> Clock:
        ticks = self.duration_days * self.hours_per_day * self.ticks_per_hour
        if ticks > MAX_TICKS:
            raise ValueError(
                f"duration_days x hours_per_day / tick_minutes is {ticks:.4g} ticks "
                f"(expected at most {MAX_TICKS:,} ticks per run: shorten the mission "
                "or lengthen tick_minutes)"
            )
        return self

    @property
    def ticks_per_hour(self) -> float:
        return 60.0 / self.tick_minutes

    @property
    def hours_per_tick(self) -> float:
        return self.tick_minutes / 60.0

    @property
    def duration_ticks(self) -> int:
        return int(round(self.duration_days * self.hours_per_day * self.ticks_per_hour))


Transitions = dict[str, dict[str, Probability]]


def check_transitions(table: dict[str, dict[str, float]]) -> dict[str, dict[str, float]]:
    """A full crew transition table whose rows sum to 1 (within ROW_SUM_TOLERANCE).

    Raises ``FieldIssues`` (a ``ValueError``) naming every bad row or entry.
    """
    issues: list[tuple[tuple, str]] = []
    expected_rows = ", ".join(CREW_LOCATIONS)
    for row in table:
        if row not in CREW_LOCATIONS:
            issues.append(((row,), f"unknown location {row!r} (expected rows {expected_rows})"))
    for row in CREW_LOCATIONS:
        if row not in table:
            issues.append(((), f"row {row!r} is missing (expected rows {expected_rows})"))
            continue
        entries = table[row]
        bad = [c for c in entries if c not in CREW_LOCATIONS]
        for col in bad:
            issues.append(
                ((row, col), f"unknown location {col!r} (expected columns {expected_rows})")
            )
        missing = [c for c in CREW_LOCATIONS if c not in entries]
        for col in missing:
            issues.append(
                ((row,), f"entry {row}->{col} is missing (expected all of {expected_rows})")
            )
        if bad or missing:
            continue
        total = sum(entries.values())
        if abs(total - 1.0) > ROW_SUM_TOLERANCE:
            issues.append(
                (
                    (row,),
                    f"row {row!r} sums to {total:.10g} "
                    f"(expected 1 within tolerance {ROW_SUM_TOLERANCE:g})",
                )
            )
    if issues:
        raise FieldIssues(issues)
    return {r: {c: float(table[r][c]) for c in CREW_LOCATIONS} for r in CREW_LOCATIONS}


class TransitionPrior(Strict):
    """Robustness: each crew member's table drawn per run from a Dirichlet per row,
    centred on the scenario's table, with this concentration (larger = closer)."""

    concentration: bounded(0.0, 1e9, lo_open=True) = 100.0


class Crew(Strict):
    """Local crew location model (model-spec section 3)."""

    transitions: Transitions = Field(default_factory=lambda: copy.deepcopy(DEFAULT_TRANSITIONS))
    initial_location: Literal["sleeping", "habitat", "eva"] = "habitat"
    transition_prior: TransitionPrior | None = None

    _check = field_validator("transitions")(classmethod(lambda cls, v: check_transitions(v)))


class Ground(Strict):
    """Ground controller duty cycle (model-spec section 3)."""

    on_duty_hours: HumanHours = 8.0
    off_duty_hours: HumanHours = 12.0

    @property
    def cycle_hours(self) -> float:
        return self.on_duty_hours + self.off_duty_hours


class Humans(Strict):
    """State dynamics shared by crew and controllers (model-spec section 3)."""

    meal_mean_hours: HumanHours = 3.0
    stress_mean_hours: HumanHours = 4.0
    stress_decay_per_tick: NonNegativeFloat = 0.1
    stress_per_change: NonNegativeFloat = 1.0
    proficiency_start: PositiveFloat = 1.0
    proficiency_step: NonNegativeFloat = 0.1
    proficiency_cap: PositiveFloat | None = None


class ActorSpec(Strict):
    """One actor. Kind-specific fields left unset take the kind's defaults."""

    name: Name
    kind: Literal["crew", "ground"]
    initial_location: Literal["sleeping", "habitat", "eva"] | None = None
    transitions: Transitions | None = None
    phase_hours: bounded(0.0, HOURS_MAX) | None = None

    @field_validator("transitions")
    @classmethod
    def _rows(cls, v: Transitions | None) -> Transitions | None:
        return None if v is None else check_transitions(v)

    @model_validator(mode="after")
    def _kind_fields(self) -> ActorSpec:
        if self.kind == "ground" and (self.initial_location or self.transitions):
            raise ValueError(
                "initial_location and transitions apply to crew only (ground controllers follow duty shifts)"
            )
        if self.kind == "crew" and self.phase_hours is not None:
            raise ValueError(
                "phase_hours given for a crew member (expected it on ground controllers only)"
            )
        return self


class SubtaskType(Strict):
    """A subtask type. The task-mode fields are ignored in periodic mode."""

    name: Name
    # 0.6 seconds to a year: task mode simulates mission minutes / this many subtasks
    duration_minutes: bounded(0.01, MINUTES_MAX) = 30.0
    failure_probability: Probability = 0.2


class Failures(Strict):
    """How failures arise (model-spec section 4)."""

    mode: Literal["periodic", "tasks"] = "periodic"
    every_ticks: bounded_int(1, MAX_TICKS) = 1
    robots: Annotated[list[Name], Field(max_length=MAX_ROBOTS)] = Field(
        default_factory=lambda: ["Robot-1"]
    )

    @field_validator("robots")
    @classmethod
    def _robots(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("no robots (expected at least one robot name)")
        if len(set(v)) != len(v):
            raise ValueError("a robot name is listed twice (expected unique robot names)")
        return v


# Beta shape parameters and cost ranges: at most a million
IntRange = tuple[bounded_int(-1_000_000, 1_000_000), bounded_int(-1_000_000, 1_000_000)]
FloatRange = tuple[bounded(-FACTOR_MAX, FACTOR_MAX), bounded(-FACTOR_MAX, FACTOR_MAX)]


class Rewards(Strict):
    """The hidden reward model's population draw (model-spec section 5)."""

    population_seed: Seed = 1
    crew_successes: IntRange = (1, 10)
    ground_successes: IntRange = (5, 10)
    failures: IntRange = (1, 10)
    cost: FloatRange = (1.0, 10.0)
    asleep_penalty: NonNegativeFloat = 100.0
    eva_penalty: NonNegativeFloat = 10.0
    noise_sd: NonNegativeFloat = 0.0

    @field_validator("crew_successes", "ground_successes", "failures", "cost")
    @classmethod
    def _range(cls, v: tuple) -> tuple:
        lo, hi = v
        if lo <= 0 or hi < lo:
            raise ValueError(f"got [{lo}, {hi}] (expected [low, high] with 0 < low <= high)")
        return v


class Context(Strict):
    """What the policy sees (the reward model always uses the spec's features)."""

    shared: list[Literal["season", "light"]] = Field(default_factory=lambda: list(SHARED_FEATURES))
    actor: list[str] = Field(default_factory=lambda: list(REWARD_ACTOR_FEATURES))

    @field_validator("actor")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        unknown = [f for f in v if f not in POLICY_ACTOR_FEATURES]
        if unknown:
            raise ValueError(
                f"unknown feature(s) {', '.join(map(repr, unknown))} "
                f"(expected any of {', '.join(POLICY_ACTOR_FEATURES)})"
            )
        if len(set(v)) != len(v):
            raise ValueError("a feature is listed twice (expected each feature once)")
        return v


class PolicySpec(BaseModel):
    """A policy by registry name, an optional label, and constructor parameters."""

    model_config = ConfigDict(extra="allow", frozen=True)

    name: str
    label: Name | None = None

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})

    @property
    def display(self) -> str:
        return self.label or self.name

    @model_validator(mode="after")
    def _known(self) -> PolicySpec:
        from policies import registry

        known = registry.names()
        try:
            cls = registry.get(self.name)
        except registry.UnknownPolicyError:
            near = difflib.get_close_matches(self.name, known, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise FieldIssues(
                [(("name",), f"unknown policy {self.name!r} ({hint}known: {', '.join(known)})")]
            ) from None
        issues: list[tuple[tuple, str]] = []
        if self.label is None:
            # the registry name is then the label the ledger holds
            try:
                check_name(self.name)
            except ValueError as exc:
                issues.append((("name",), f"{exc} (give this policy a 'label')"))
        accepted = registry.constructor_parameters(cls)
        issues.extend(registry.check_parameters(cls, self.params))
        for key in self.params:
            if key not in accepted:
                near = difflib.get_close_matches(key, list(accepted), n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                issues.append(
                    (
                        (key,),
                        f"policy {self.name!r} takes no parameter {key!r} "
                        f"({hint}it takes: {', '.join(accepted) or 'none'})",
                    )
                )
        for key, default in accepted.items():
            if default is inspect.Parameter.empty and key not in self.params:
                issues.append(((), f"policy {self.name!r} needs parameter {key!r} (none given)"))
        if not issues:
            # build it once now, so that a value the constructor rejects is reported
            # here and not as a failed run in every worker
            try:
                registry.make(self.name, self.params)
            except Exception as exc:  # noqa: BLE001 - any constructor complaint is bad input
                issues.append(
                    (
                        (),
                        f"policy {self.name!r} rejected its parameters: {exc} "
                        f"(parameters: {', '.join(accepted) or 'none'})",
                    )
                )
        if issues:
            raise FieldIssues(issues)
        return self


class Output(Strict):
    """Where and how results are written."""

    dir: str | None = None
    compress: bool = False

    @field_validator("dir")
    @classmethod
    def _inside(cls, v: str | None) -> str | None:
        # A shared file must not pick where it writes: an absolute folder or one
        # outside the current folder comes only from --out, which the user types.
        if v is None:
            return v
        parts = v.replace("\\", "/").split("/")
        if (
            v.startswith(("/", "~"))
            or ":" in v
            or any(p in ("", ".", "..") or not CELL_NAME.fullmatch(p) for p in parts)
        ):
            raise ValueError(
                f"got {v!r} (expected a relative folder below the current one, such as "
                "results/mars: parts of letters, digits, '_', '.', '-', no '..'; "
                "choose any other folder with --out)"
            )
        return v

    trace_run: bounded_int(0, MAX_RUNS) | None = 0


class Analysis(Strict):
    """Which comparison the crossover statistic makes."""

    crossover_policy: str = "linucb_hybrid"
    crossover_reference: str = "informed_static"
    # a z-score: 100 standard errors is beyond any test
    z: bounded(0.0, 100.0, lo_open=True) = 5.0


class Sweep(Strict):
    """A factorial grid: each key a dotted field path, each value the list of values."""

    grid: dict[str, list[Any]]

    @field_validator("grid")
    @classmethod
    def _nonempty(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        if not v:
            raise ValueError("the grid names no field (expected field.path: [values, ...])")
        issues = [
            ((path,), "no values (expected a non-empty list)")
            for path, values in v.items()
            if not values
        ]
        if issues:
            raise FieldIssues(issues)
        cells = math.prod(len(values) for values in v.values())
        if cells > MAX_CELLS:
            # every cell is validated at load, and each is a study of its own
            raise ValueError(f"got {cells} cells (expected at most {MAX_CELLS} cells per sweep)")
        return v


class Executor(Strict):
    """Kept so that old files read; a scheduler is never chosen by a file.

    Connecting to a Dask scheduler runs and unpickles whatever it sends, so only the
    user may choose one: ``--scheduler`` or ``run_study(executor=...)``.
    """

    dask: str | None = None

    @field_validator("dask")
    @classmethod
    def _not_from_a_file(cls, v: str | None) -> str | None:
        if v is not None:
            raise ValueError(
                f"got {v!r} (expected no scheduler here: a scenario cannot choose a Dask "
                "scheduler, since connecting to one runs the code it sends; pass "
                f"--scheduler {v} on the command line if you control that cluster)"
            )
        return v


def _default_policies() -> list[PolicySpec]:
    return [
        PolicySpec(name=n)
        for n in ("random", "uninformed_static", "informed_static", "linucb_hybrid", "klempucb")
    ]


class Scenario(Strict):
    """A complete, validated scenario. Build with ``load_scenario`` or ``Scenario.from_dict``."""

    name: Name
    description: str = ""
    clock: Clock = Field(default_factory=Clock)
    actors: Annotated[list[ActorSpec], Field(max_length=MAX_ACTORS)]
    subtasks: Annotated[list[SubtaskType], Field(max_length=MAX_SUBTASKS)] = Field(
        default_factory=lambda: [
            SubtaskType(name=n) for n in ("navigate", "manipulate", "handle_sample")
        ]
    )
    crew: Crew = Field(default_factory=Crew)
    ground: Ground = Field(default_factory=Ground)
    humans: Humans = Field(default_factory=Humans)
    failures: Failures = Field(default_factory=Failures)
    rewards: Rewards = Field(default_factory=Rewards)
    context: Context = Field(default_factory=Context)
    policies: Annotated[list[PolicySpec], Field(max_length=MAX_POLICIES)] = Field(
        default_factory=_default_policies
    )
    runs: bounded_int(1, MAX_RUNS) = 20
    seed: Seed = 2018
    output: Output = Field(default_factory=Output)
    analysis: Analysis = Field(default_factory=Analysis)
    executor: Executor = Field(default_factory=Executor)
    sweep: Sweep | None = None
    # beyond the study (mission.options): each absent by default, the study's model
    tasks: Tasks | None = None
    assistance: Assistance | None = None
    light_time: LightTime | None = None
    drift: Drift | None = None
    schedule: Schedule | None = None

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
        return v

    @field_validator("policies", mode="before")
    @classmethod
    def _policy_names(cls, v: Any) -> Any:
        # `policies: [random, informed_static]` is shorthand for `- name: random`, ...
        if isinstance(v, list):
            return [{"name": p} if isinstance(p, str) else p for p in v]
        return v

    @field_validator("actors")
    @classmethod
    def _unique_actors(cls, v: list[ActorSpec]) -> list[ActorSpec]:
        if not v:
            raise ValueError("no actors (expected at least one crew member or ground controller)")
        _refuse_repeats(
            [a.name for a in v], "actor name {!r} is used twice (expected unique actor names)"
        )
        return v

    @field_validator("subtasks")
    @classmethod
    def _unique_subtasks(cls, v: list[SubtaskType]) -> list[SubtaskType]:
        if not v:
            raise ValueError("no subtask types (expected at least one)")
        _refuse_repeats(
            [sub.name for sub in v], "subtask type {!r} is listed twice (expected unique names)"
        )
        return v

    @field_validator("policies")
    @classmethod
    def _unique_labels(cls, v: list[PolicySpec]) -> list[PolicySpec]:
        if not v:
            raise ValueError("no policies (expected at least one)")
        _refuse_repeats(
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
        return _validate(data, source, lines={})

    def resolved(self) -> dict[str, Any]:
        """Every field with defaults filled in: the file that repeats this run exactly."""
        return self.model_dump(mode="json", exclude_none=False)

    def resolved_yaml(self) -> str:
        return yaml.safe_dump(self.resolved(), sort_keys=False, default_flow_style=None)

    def fingerprint(self) -> str:
        """Hash of the resolved scenario: a changed field changes it."""
        text = json.dumps(self.resolved(), sort_keys=True)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


#: the columns a warm start reads besides z_* and x_* (policies.warmstart)
PRIOR_COLUMNS = ("subtask", "actor", "observed_reward")
# (path, size, mtime) -> (columns, actors, subtasks): each worker validates the
# resolved scenario again, and a prior ledger may be large
_PRIOR_CACHE: dict[tuple, tuple[tuple[str, ...], frozenset, frozenset]] = {}


def _prior_contents(path: Path) -> tuple[tuple[str, ...], frozenset, frozenset]:
    import pandas as pd

    stat = path.stat()
    key = (str(path.resolve()), stat.st_size, stat.st_mtime_ns)
    if key not in _PRIOR_CACHE:
        header = pd.read_csv(path, nrows=0)
        columns = tuple(header.columns)
        actors: set[str] = set()
        subtasks: set[str] = set()
        if {"actor", "subtask"} <= set(columns):
            chunks = pd.read_csv(
                path,
                usecols=["actor", "subtask"],
                dtype=str,
                keep_default_na=False,
                chunksize=1_000_000,
            )
            for chunk in chunks:
                actors.update(chunk["actor"].unique())
                subtasks.update(chunk["subtask"].unique())
        _PRIOR_CACHE[key] = (columns, frozenset(actors), frozenset(subtasks))
    return _PRIOR_CACHE[key]


def prior_problem(prior: str, s: Scenario) -> str | None:
    """Why the ledger ``prior`` cannot warm-start a policy of ``s``, or None.

    The warm start (``policies.warmstart``) needs the file, its columns ``subtask``,
    ``actor``, ``observed_reward``, ``z_*`` and ``x_*`` of this scenario's context,
    and only actors and subtask types this scenario has.
    """
    path = Path(prior)
    expected = "expected a mission-sim ledger such as results/NAME/ledger.csv or ledger.csv.gz"
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "no such file"
        return f"{what} ({expected}; a relative path is read from the current folder)"
    try:
        columns, actors, subtasks = _prior_contents(path)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        return f"cannot be read as CSV: {reason} ({expected})"
    needed = [
        *PRIOR_COLUMNS,
        *(f"z_{f}" for f in s.context.shared),
        *(f"x_{f}" for f in s.context.actor),
    ]
    missing = [c for c in needed if c not in columns]
    if missing:
        return (
            f"lacks the column(s) {', '.join(missing)} "
            f"({expected} written with this scenario's context features)"
        )
    for what, found, known in (
        ("actor", actors, s.actor_names),
        ("subtask type", subtasks, s.subtask_names),
    ):
        unknown = sorted(found - set(known))
        if unknown:
            shown = ", ".join(map(repr, unknown[:5])) + (" ..." if len(unknown) > 5 else "")
            return (
                f"names {what}(s) {shown} that this scenario does not have "
                f"(expected a ledger of this scenario's {what}s: {', '.join(known)})"
            )
    return None


def events_per_run_bound(s: Scenario) -> float:
    """An upper estimate of one run's assignment events (per policy).

    Periodic mode: one per robot every ``every_ticks`` ticks. Task mode: at most one
    per subtask a robot can do in the mission (mission minutes / the shortest mean
    subtask duration, x 4 for the spread of the duration draws).
    """
    ticks = s.clock.duration_ticks
    robots = len(s.failures.robots)
    if s.failures.mode == "tasks":
        shortest = min(sub.duration_minutes for sub in s.subtasks)
        return robots * 4 * ticks * s.clock.tick_minutes / shortest
    return robots * (ticks // s.failures.every_ticks + 1)


def expand_actors(v: Any) -> Any:
    """Accept ``{crew: 2, ground: [Earth-1, {...}]}`` or a list of actor mappings."""
    return _expand_actors(v)[0]


def _expand_actors(v: Any) -> tuple[Any, list[tuple]]:
    """The actor list and, for each actor, the path below ``actors`` it came from.

    Error locations from pydantic index the expanded list; the origins map them
    back to the YAML the analyst wrote (``actors.ground[1]``, not ``actors[3]``).
    """
    if not isinstance(v, dict):
        return v, [(i,) for i in range(len(v))] if isinstance(v, list) else []
    issues: list[tuple[tuple, str]] = []
    for k in v:
        if k not in ("crew", "ground"):
            near = difflib.get_close_matches(str(k), ["crew", "ground"], n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            issues.append(
                ((k,), f"unknown actor kind {k!r} ({hint}expected 'crew' and/or 'ground')")
            )
    out: list[Any] = []
    origins: list[tuple] = []
    expected = "expected a count >= 0 or a list of names"
    for kind in ("crew", "ground"):
        entry = v.get(kind, 0)
        if entry is None:
            entry = 0
        if isinstance(entry, bool) or not isinstance(entry, int | list):
            issues.append(((kind,), f"got {_describe(entry)} ({expected})"))
        elif isinstance(entry, int):
            if not 0 <= entry <= MAX_ACTORS:
                issues.append(((kind,), f"got {entry} ({expected}, at most {MAX_ACTORS})"))
                continue
            prefix = "Crew" if kind == "crew" else "Ground"
            out.extend({"name": f"{prefix}-{i + 1}", "kind": kind} for i in range(entry))
            origins.extend((kind,) for _ in range(entry))
        else:
            for i, item in enumerate(entry):
                if isinstance(item, str):
                    out.append({"name": item, "kind": kind})
                elif isinstance(item, dict):
                    out.append({**item, "kind": kind})
                else:
                    issues.append(
                        ((kind, i), f"got {_describe(item)} (expected a name or a mapping)")
                    )
                    continue
                origins.append((kind, i))
    if issues:
        raise FieldIssues(issues)
    return out, origins


def _describe(value: Any) -> str:
    """A value as an error message shows it: scalars as written, containers by kind."""
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list | tuple):
        return "a list"
    if value is None:
        return "nothing (null)"
    return repr(value)


# --------------------------------------------------------------------------------------
# errors with file and line


@dataclass(frozen=True, slots=True)
class Problem:
    """One thing wrong with a scenario file."""

    file: str
    line: int | None
    path: str
    message: str

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        return f"{where}: {self.path}: {self.message}" if self.path else f"{where}: {self.message}"


class ScenarioError(Exception):
    """A scenario could not be read or validated; ``problems`` lists every reason."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# YAML tags a scenario may use: plain data only. Anything else (``!!python/object``,
# custom ``!tags``) is refused before any object is constructed.
_SAFE_TAGS = frozenset(
    f"tag:yaml.org,2002:{t}" for t in ("str", "int", "float", "bool", "null", "map", "seq")
)


def _scan_nodes(node: yaml.Node, source: str, path: tuple = ()) -> list[Problem]:
    """Unsafe tags and duplicate keys anywhere in the composed document, all of them."""
    problems: list[Problem] = []
    line = node.start_mark.line + 1
    if node.tag not in _SAFE_TAGS:
        tag = node.tag.replace("tag:yaml.org,2002:", "!!")
        problems.append(
            Problem(
                source,
                line,
                _dotted(path),
                f"YAML tag {tag!r} is not allowed (expected plain YAML: mappings, lists, "
                "text, numbers, true/false; tags that build objects are refused)",
            )
        )
        return problems
    if isinstance(node, yaml.MappingNode):
        seen: dict[str, int] = {}
        for key_node, value_node in node.value:
            key = key_node.value
            key_line = key_node.start_mark.line + 1
            if not isinstance(key_node, yaml.ScalarNode):
                problems.append(
                    Problem(
                        source, key_line, _dotted(path), "a key is not plain text (expected a name)"
                    )
                )
                continue
            if key in seen:
                problems.append(
                    Problem(
                        source,
                        key_line,
                        _dotted((*path, key)),
                        f"key {key!r} appears twice (expected once; first on line {seen[key]})",
                    )
                )
            else:
                seen[key] = key_line
            problems.extend(_scan_nodes(key_node, source, path))
            problems.extend(_scan_nodes(value_node, source, (*path, key)))
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            problems.extend(_scan_nodes(item, source, (*path, i)))
    return problems


def _line_map(node: yaml.Node | None, path: tuple = (), out: dict | None = None) -> dict:
    """Map each key path (tuple of keys / list indices) to its 1-based line."""
    out = {} if out is None else out
    if node is None:
        return out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = _scalar_key(key_node)
            out[(*path, key)] = key_node.start_mark.line + 1
            _line_map(value_node, (*path, key), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _line_map(item, (*path, i), out)
    return out


def _scalar_key(key_node: yaml.Node) -> Any:
    """The key as the loaded mapping will hold it (``1:`` is the int 1, not '1')."""
    if key_node.tag == "tag:yaml.org,2002:str" or not isinstance(key_node, yaml.ScalarNode):
        return key_node.value
    try:
        return yaml.safe_load(key_node.value)
    except yaml.YAMLError:
        return key_node.value


# Limits of a scenario file, far above any real one (the largest shipped is 3 KB):
# a hostile file must fail in well under a second, not hang or exhaust the stack.
MAX_FILE_BYTES = 1_000_000
#: mappings and lists nested deeper than this (the deepest real path has 6 levels)
MAX_DEPTH = 50
#: YAML nodes once every alias is expanded (a 1 KB alias bomb reaches 10^9)
MAX_NODES = 100_000


def _check_structure(text: str, source: str) -> None:
    """Refuse too deep nesting and too many nodes with aliases expanded.

    Reads parser events only: nothing is composed or built, and the parser keeps
    its state on a list, so a 100,000-deep list costs no recursion. An alias counts
    the nodes of its anchor, as every later consumer (line map, loader, validation)
    would walk them.
    """
    depth = 0
    total = 0
    starts: list[tuple[int, str | None]] = []
    sizes: dict[str, int] = {}
    for event in yaml.parse(text, Loader=yaml.SafeLoader):
        line = event.start_mark.line + 1
        if isinstance(event, yaml.CollectionStartEvent):
            depth += 1
            if depth > MAX_DEPTH:
                raise ScenarioError(
                    [
                        Problem(
                            source,
                            line,
                            "",
                            f"mappings and lists nested more than {MAX_DEPTH} deep "
                            f"(expected at most {MAX_DEPTH} levels)",
                        )
                    ]
                )
            starts.append((total, event.anchor))
            total += 1
        elif isinstance(event, yaml.CollectionEndEvent):
            depth -= 1
            begun, anchor = starts.pop()
            if anchor is not None:
                sizes[anchor] = total - begun
        elif isinstance(event, yaml.ScalarEvent):
            total += 1
            if event.anchor is not None:
                sizes[event.anchor] = 1
        elif isinstance(event, yaml.AliasEvent):
            total += sizes.get(event.anchor, 1)
        if total > MAX_NODES:
            raise ScenarioError(
                [
                    Problem(
                        source,
                        line,
                        "",
                        f"more than {MAX_NODES:,} values once aliases (*name) are expanded "
                        f"(expected at most {MAX_NODES:,}; an alias repeats its whole anchor)",
                    )
                ]
            )


def _read_yaml(path: Path) -> tuple[Any, dict]:
    source = str(path)
    if not path.exists():
        raise ScenarioError(
            [Problem(source, None, "", "no such file (expected a scenario YAML file)")]
        )
    if path.is_dir():
        raise ScenarioError(
            [Problem(source, None, "", "is a folder (expected a scenario YAML file)")]
        )
    if not path.is_file():
        raise ScenarioError(
            [Problem(source, None, "", "is not a regular file (expected a scenario YAML file)")]
        )
    try:
        # one byte more than allowed tells a file at the limit from a larger one
        with path.open("rb") as fh:
            raw = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(
            [Problem(source, None, "", f"cannot be read: {exc} (expected UTF-8 text)")]
        ) from None
    if len(raw) > MAX_FILE_BYTES:
        raise ScenarioError(
            [
                Problem(
                    source,
                    None,
                    "",
                    f"is larger than {MAX_FILE_BYTES:,} bytes "
                    f"(expected a scenario file of at most {MAX_FILE_BYTES:,} bytes)",
                )
            ]
        )
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(
            [Problem(source, None, "", f"cannot be read: {exc} (expected UTF-8 text)")]
        ) from None
    if not text.strip() or all(
        not ln.strip() or ln.lstrip().startswith("#") for ln in text.splitlines()
    ):
        raise ScenarioError(
            [
                Problem(
                    source,
                    None,
                    "",
                    "file is empty (expected a scenario mapping with at least name and actors)",
                )
            ]
        )
    try:
        _check_structure(text, source)
        # compose only: builds YAML nodes, never Python objects
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        what = exc.problem or "invalid YAML"
        context = ""
        if exc.context and exc.context_mark is not None:
            context = f" ({exc.context}, which starts on line {exc.context_mark.line + 1})"
        raise ScenarioError(
            [Problem(source, line, "", f"YAML syntax error: {what}{context}")]
        ) from None
    except yaml.YAMLError as exc:
        raise ScenarioError([Problem(source, None, "", f"YAML syntax error: {exc}")]) from None
    if node is None:
        raise ScenarioError(
            [
                Problem(
                    source,
                    None,
                    "",
                    "file is empty (expected a scenario mapping with at least name and actors)",
                )
            ]
        )
    problems = _scan_nodes(node, source)
    if problems:
        raise ScenarioError(problems)
    if not isinstance(node, yaml.MappingNode):
        kind = "a list" if isinstance(node, yaml.SequenceNode) else f"the value {node.value!r}"
        raise ScenarioError(
            [
                Problem(
                    source,
                    node.start_mark.line + 1,
                    "",
                    f"got {kind} (expected a mapping of fields such as name: and actors:)",
                )
            ]
        )
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:  # pragma: no cover - compose and scan accepted it
        raise ScenarioError([Problem(source, None, "", f"YAML error: {exc}")]) from None
    return data, _line_map(node)


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file. ``overrides`` maps dotted paths to values.

    Raises ``ScenarioError`` with every problem found, each naming file, line and field.
    """
    path = Path(path)
    data, lines = _read_yaml(path)
    if not overrides:
        return _load_data(data, path, lines)
    # The file's own values are validated first: an override must not hide an
    # invalid value that the next run without it would meet.
    problems: list[Problem] = []
    try:
        _load_data(copy.deepcopy(data), path, lines)
    except ScenarioError as exc:
        problems.extend(exc.problems)
    given = f"command line, overriding {path}"
    for dotted, value in overrides.items():
        try:
            set_path(data, dotted, value)
        except KeyError:
            problems.append(
                Problem(
                    given, None, dotted, "cannot be overridden here (its parent is not a mapping)"
                )
            )
    if not problems:
        try:
            return _load_data(data, path, lines)
        except ScenarioError as exc:
            for p in exc.problems:
                if any(p.path == d or p.path.startswith((f"{d}.", f"{d}[")) for d in overrides):
                    p = Problem(given, None, p.path, p.message)
                problems.append(p)
    raise ScenarioError(problems)


def _load_data(data: dict[str, Any], path: Path, lines: dict) -> Scenario:
    scenario = _validate(data, str(path), lines)
    if scenario.sweep is not None:
        # every cell is validated now, so that no combination fails after runs started
        line = lines.get(("sweep", "grid")) or lines.get(("sweep",))
        try:
            expand_sweep(scenario)
        except ScenarioError as exc:
            raise ScenarioError(
                [
                    Problem(
                        str(path),
                        line,
                        "sweep.grid",
                        f"cell {p.file.split(' cell ', 1)[-1]}: {p.path}: {p.message}",
                    )
                    for p in exc.problems
                ]
            ) from None
    return scenario


def _validate(data: dict[str, Any], source: str, lines: dict) -> Scenario:
    problems: list[Problem] = []
    try:
        origins = _expand_actors(data.get("actors"))[1] if isinstance(data, dict) else []
    except FieldIssues:
        origins = []
    scenario = None
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        for err in exc.errors():
            problems.extend(_problems(err, source, lines, origins))
    sweep = data.get("sweep") if isinstance(data, dict) else None
    grid = sweep.get("grid") if isinstance(sweep, dict) else None
    if isinstance(grid, dict):
        for dotted, values in grid.items():
            problems.extend(
                _check_sweep_path(
                    data, str(dotted), values, source, lines, check_values=scenario is not None
                )
            )
    if problems:
        raise ScenarioError(_dedupe(problems))
    assert scenario is not None
    scenario._source = copy.deepcopy(data)
    return scenario


def _dedupe(problems: list[Problem]) -> list[Problem]:
    seen, out = set(), []
    for p in problems:
        if str(p) not in seen:
            seen.add(str(p))
            out.append(p)
    # file order: the analyst reads them top to bottom; stable within a line
    return sorted(out, key=lambda p: p.line or 0)


def _model_for(loc: tuple) -> type[BaseModel] | None:
    """The model class that owns the field at ``loc`` (for did-you-mean hints)."""
    model: Any = Scenario
    for part in loc[:-1]:
        if isinstance(part, int):
            continue
        field = getattr(model, "model_fields", {}).get(part)
        if field is None:
            return None
        ann = field.annotation
        model = _first_model(ann)
        if model is None:
            return None
    return model


def _first_model(ann: Any) -> type[BaseModel] | None:
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in getattr(ann, "__args__", ()) or ():
        found = _first_model(arg)
        if found is not None:
            return found
    return None


def _number_kind(bound: Any) -> str:
    return (
        "a whole number" if isinstance(bound, int) and not isinstance(bound, bool) else "a number"
    )


def _bound(bound: Any) -> str:
    if bound == SEED_MAX:
        return "2**63 - 1"
    if isinstance(bound, float) and bound.is_integer() and abs(bound) < 1e16:
        return str(int(bound))
    return f"{bound:.6g}" if isinstance(bound, float) else str(bound)


_NUMBER_ERRORS = frozenset(
    {
        "greater_than",
        "greater_than_equal",
        "less_than",
        "less_than_equal",
        "finite_number",
        "float_type",
        "float_parsing",
        "int_type",
        "int_parsing",
        "int_parsing_size",
        "int_from_float",
    }
)


def _field_range(loc: tuple) -> str | None:
    """ "a number > 0 and <= 1440" for the numeric field at ``loc``, from its bounds."""
    if not loc:
        return None
    owner = _model_for(loc)
    field = getattr(owner, "model_fields", {}).get(loc[-1]) if owner is not None else None
    if field is None:
        return None
    parts = []
    whole = False
    metadata = list(field.metadata)
    for ann in (field.annotation, *getattr(field.annotation, "__args__", ())):
        whole = whole or ann is int
        # an optional bounded number: the bounds sit on the union's member
        for extra in getattr(ann, "__metadata__", ()):
            metadata.extend(getattr(extra, "metadata", [extra]))
            whole = whole or getattr(ann, "__origin__", None) is int
    for meta in metadata:
        for attr, sign in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
            value = getattr(meta, attr, None)
            if value is not None:
                parts.append(f"{sign} {_bound(value)}")
    if not parts:
        return None
    kind = "a whole number" if whole else "a finite number"
    return f"expected {kind} {' and '.join(parts)}"


def _expected(err: dict, loc: tuple = ()) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind in _NUMBER_ERRORS:
        ranged = _field_range(loc)
        if ranged is not None:
            return ranged
    if kind == "int_parsing_size":
        return "expected a whole number of at most 19 digits"
    if kind == "greater_than":
        return f"expected {_number_kind(ctx.get('gt'))} > {_bound(ctx.get('gt'))}"
    if kind == "greater_than_equal":
        return f"expected {_number_kind(ctx.get('ge'))} >= {_bound(ctx.get('ge'))}"
    if kind == "less_than_equal":
        return f"expected {_number_kind(ctx.get('le'))} <= {_bound(ctx.get('le'))}"
    if kind == "less_than":
        return f"expected {_number_kind(ctx.get('lt'))} < {_bound(ctx.get('lt'))}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "expected a whole number"
    if kind in ("float_type", "float_parsing", "finite_number"):
        return "expected a finite number"
    if kind in ("bool_type", "bool_parsing"):
        return "expected true or false"
    if kind == "string_type":
        return "expected text"
    if kind == "string_too_short":
        return "expected non-empty text"
    if kind == "string_pattern_mismatch":
        return "expected letters, digits, '_', '.' or '-' only"
    if kind in ("list_type", "tuple_type"):
        return "expected a list"
    if kind in ("too_short", "too_long"):
        return f"expected {ctx.get('min_length', ctx.get('max_length'))} item(s)"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return "expected a mapping"
    if kind == "literal_error":
        return f"expected one of {ctx.get('expected')}"
    if kind == "missing":
        return "this field is required"
    return ""


_MODEL_NAMES = frozenset(
    {
        "Clock",
        "TransitionPrior",
        "Crew",
        "Ground",
        "Humans",
        "ActorSpec",
        "SubtaskType",
        "Failures",
        "Rewards",
        "Context",
        "PolicySpec",
        "Output",
        "Analysis",
        "Sweep",
        "Executor",
        "Scenario",
    }
)


def _clean_loc(raw: tuple, origins: list[tuple]) -> tuple:
    # pydantic inserts validator and union-member tags into loc; they name no YAML key
    loc = tuple(
        p
        for p in raw
        if not (isinstance(p, str) and ("[" in p or p.startswith("function-") or p in _MODEL_NAMES))
    )
    if len(loc) >= 2 and loc[0] == "actors" and isinstance(loc[1], int) and loc[1] < len(origins):
        loc = ("actors", *origins[loc[1]], *loc[2:])
    return loc


def _line_for(loc: tuple, lines: dict) -> int | None:
    for cut in range(len(loc), -1, -1):
        if loc[:cut] in lines:
            return lines[loc[:cut]]
    return None


def _problems(err: dict, source: str, lines: dict, origins: list[tuple]) -> list[Problem]:
    """One pydantic error as one or more ``Problem`` s at the right YAML lines."""
    error = (err.get("ctx") or {}).get("error")
    if isinstance(error, FieldIssues):
        base = tuple(err["loc"])
        out = []
        for sub, message in error.issues:
            loc = _clean_loc((*base, *sub), origins)
            out.append(Problem(source, _line_for(loc, lines), _dotted(loc), message))
        return out
    return [_problem(err, source, lines, origins)]


def _problem(err: dict, source: str, lines: dict, origins: list[tuple] | None = None) -> Problem:
    loc = _clean_loc(tuple(err["loc"]), origins or [])
    path = _dotted(loc)
    line = _line_for(loc, lines)
    kind = err["type"]
    if kind == "extra_forbidden":
        owner = _model_for(_clean_loc(tuple(err["loc"]), []))
        fields = list(owner.model_fields) if owner else []
        near = difflib.get_close_matches(str(loc[-1]), fields, n=1)
        hint = f"did you mean {near[0]!r}?" if near else f"expected one of: {', '.join(fields)}"
        return Problem(source, line, path, f"unknown key {loc[-1]!r} ({hint})")
    if kind == "missing":
        return Problem(source, line, path, "missing (this field is required)")
    expected = _expected(err, loc)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        return Problem(source, line, path, msg[len("Value error, ") :])
    if expected:
        got = _describe(err.get("input"))
        return Problem(source, line, path, f"got {got} ({expected})")
    if "input" in err:
        msg = f"{msg}, got {_describe(err['input'])}"
    return Problem(source, line, path, msg)


def _dotted(loc: tuple) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


# --------------------------------------------------------------------------------------
# dotted paths (overrides and sweeps)


def set_path(data: dict[str, Any], dotted: str, value: Any) -> None:
    """Set ``a.b.c`` in nested mappings, creating intermediate mappings."""
    parts = dotted.split(".")
    node = data
    for part in parts[:-1]:
        nxt = node.get(part)
        if not isinstance(nxt, dict):
            nxt = {} if nxt is None else nxt
            if not isinstance(nxt, dict):
                raise KeyError(dotted)
            node[part] = nxt
        node = nxt
    node[parts[-1]] = value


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
            model = _first_model(ann)
            if model is None:
                return f"names no field: {'.'.join(parts[: i + 1])} has no sub-fields"
    return None


def field_exists(dotted: str) -> bool:
    """Whether a dotted path names a scenario field (``actors.crew`` included)."""
    return _path_problem(dotted) is None


def _check_sweep_path(
    data: dict, dotted: str, values: Any, source: str, lines: dict, check_values: bool = True
) -> list[Problem]:
    line = lines.get(("sweep", "grid", dotted)) or lines.get(("sweep", "grid"))
    where = f"sweep.grid.{dotted}"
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
        return []  # the grid's own type errors come from the model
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
            origins = _expand_actors(cell.get("actors"))[1]
        except FieldIssues:
            origins = []
        try:
            Scenario.model_validate(cell)
        except ValidationError as exc:
            for err in exc.errors():
                for p in _problems(err, source, lines, origins):
                    problems.append(
                        Problem(source, line, where, f"value {value!r}: {p.path}: {p.message}")
                    )
    return problems


# --------------------------------------------------------------------------------------
# sweeps


@dataclass(frozen=True, slots=True)
class Cell:
    """One point of a sweep grid: its folder name, swept values and scenario."""

    name: str
    values: dict[str, Any]
    scenario: Scenario


# Longest slug of one swept value before the cell name uses its grid index instead:
# folder names stay readable in a shell and well under path-length limits.
_SLUG_MAX = 40


#: what a cell folder name may be: one path component, never absolute, never ``..``
CELL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+=-]*")
#: the longest cell folder name (file systems allow 255 bytes per component)
CELL_NAME_MAX = 200


def _ascii_safe(text: str, keep: str) -> str:
    """ASCII letters, digits and ``keep`` stay; anything else (``/``, ``\\``, spaces,
    unicode, which may normalise to other bytes on another file system) is ``_``,
    and runs of dots are one dot, so no slug contains ``..``."""
    out = "".join(ch if (ch.isascii() and ch.isalnum()) or ch in keep else "_" for ch in text)
    return re.sub(r"\.{2,}", ".", out)


def _slug_text(text: str) -> str:
    """Keep characters safe in file names on every platform; others become ``_``."""
    return _ascii_safe(text, "-.+").strip("_")


def cell_name_is_safe(name: str) -> bool:
    """Whether ``name`` is one path component that stays inside any folder it is joined to."""
    return len(name) <= CELL_NAME_MAX and CELL_NAME.fullmatch(name) is not None and ".." not in name


def _slug_part(value: Any) -> str:
    """A value nested in a list or mapping: floats without a trailing ``.0`` (2.0 -> 2)."""
    if isinstance(value, dict) and not value:
        return "default"
    if isinstance(value, list | tuple) and not value:
        return "empty"
    if isinstance(value, dict):
        return "+".join(f"{_slug_text(str(k))}-{_slug_part(v)}" for k, v in value.items())
    if isinstance(value, list | tuple):
        return "+".join(_slug_part(v) for v in value)
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    return _slug_text(value if isinstance(value, str) else json.dumps(value))


def _slug(value: Any) -> str:
    """Folder-name text of one swept value.

    Scalars keep the text they always had (existing sweep folders still resume);
    ``{}`` is ``default`` (the scenario's own values), a mapping ``key-value`` pairs
    and a list its elements, both joined by ``+``.
    """
    if isinstance(value, dict | list):
        return _slug_part(value) or "x"
    text = json.dumps(value) if not isinstance(value, str) else value
    return _ascii_safe(text, "-.").strip("_") or "x"


def _grid_slugs(values: list[Any]) -> list[str]:
    """One distinct, short slug per value of one grid key.

    A slug longer than ``_SLUG_MAX`` becomes the value's grid index (``v0``, ``v1``;
    sweep.csv still holds the full value); two values with the same slug get their
    index appended so their cells never share a folder.
    """
    slugs = [_slug(v) for v in values]
    slugs = [s if len(s) <= _SLUG_MAX else f"v{i}" for i, s in enumerate(slugs)]
    # Repeated: a suffixed slug may equal another value's own slug ("a_b-1").
    # Compared without case: on macOS and Windows "A" and "a" are one folder.
    while len({s.casefold() for s in slugs}) < len(slugs):
        counts: dict[str, int] = {}
        for s in slugs:
            counts[s.casefold()] = counts.get(s.casefold(), 0) + 1
        slugs = [s if counts[s.casefold()] == 1 else f"{s}-{i}" for i, s in enumerate(slugs)]
    return slugs


def expand_sweep(scenario: Scenario) -> list[Cell]:
    """The factorial grid of a scenario's ``sweep`` block, one ``Cell`` per combination.

    Without a sweep, one cell named ``""`` (the scenario itself). Cells are ordered
    with the first grid key varying slowest.
    """
    import itertools

    if scenario.sweep is None:
        return [Cell("", {}, scenario)]
    grid = scenario.sweep.grid
    keys = list(grid)
    slugs = {k: _grid_slugs(grid[k]) for k in keys}
    cells = []
    seen: set[str] = set()
    # Indices rather than values: the same value may appear twice in a key's list.
    for n, combo in enumerate(itertools.product(*(range(len(grid[k])) for k in keys))):
        data = copy.deepcopy(scenario._source)
        data.pop("sweep", None)
        values = {k: grid[k][i] for k, i in zip(keys, combo, strict=True)}
        for dotted, value in values.items():
            set_path(data, dotted, value)
        name = "__".join(
            f"{_slug_text(k.split('.')[-1]) or 'x'}={slugs[k][i]}"
            for k, i in zip(keys, combo, strict=True)
        )
        # Too long for a folder name (many keys): the cell's position names it.
        if not cell_name_is_safe(name):
            name = f"cell-{n}"
        # Distinct slugs per key already make names distinct, unless two keys end in the
        # same field name and a slug contains "__"; the cell's position settles that.
        while name.casefold() in seen:
            name = f"{name}__{n}"
        seen.add(name.casefold())
        data["name"] = scenario.name
        cells.append(Cell(name, values, _validate(data, f"{scenario.name} cell {name}", {})))
    return cells


def json_schema() -> dict[str, Any]:
    """The JSON Schema of scenario files, for editors.

    The models' schema plus the shorthands the validators accept: ``actors`` as
    ``{crew: N | [names], ground: ...}``, ``subtasks`` as a count or a list of
    names, ``policies`` as a list of names.
    """
    schema = Scenario.model_json_schema()
    props = schema["properties"]
    group = {
        "anyOf": [
            {"type": "integer", "minimum": 0},
            {
                "type": "array",
                "items": {"anyOf": [{"type": "string", "minLength": 1}, {"type": "object"}]},
            },
        ]
    }
    props["actors"] = {
        "title": "Actors",
        "anyOf": [
            props["actors"],
            {
                "type": "object",
                "properties": {"crew": group, "ground": group},
                "additionalProperties": False,
            },
        ],
    }
    props["subtasks"] = {
        **{k: v for k, v in props["subtasks"].items() if k != "type" and k != "items"},
        "anyOf": [
            {"type": "integer", "minimum": 1},
            {
                "type": "array",
                "items": {"anyOf": [{"type": "string"}, props["subtasks"].get("items", {})]},
            },
        ],
    }
    props["policies"] = {
        **{k: v for k, v in props["policies"].items() if k != "type" and k != "items"},
        "type": "array",
        "items": {"anyOf": [{"type": "string"}, props["policies"].get("items", {})]},
    }
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema
