"""Scenarios: the YAML an analyst writes, validated into frozen pydantic models.

Every number of the model (``../shared/model-spec.md``) is a field here with the
spec's default. ``load_scenario(path)`` reads a file and either returns a
``Scenario`` or raises ``ScenarioError`` carrying *every* problem of the file, each
as ``FILE:LINE: field.path: what was wrong (what was expected)``.
"""

from __future__ import annotations

import copy
import difflib
import hashlib
import json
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

DEFAULT_TRANSITIONS = {
    "sleeping": {"sleeping": 0.99, "habitat": 0.01, "eva": 0.0},
    "habitat": {"sleeping": 0.01, "habitat": 0.98, "eva": 0.01},
    "eva": {"sleeping": 0.0, "habitat": 0.03, "eva": 0.97},
}

PositiveFloat = Annotated[float, Field(gt=0)]
NonNegativeFloat = Annotated[float, Field(ge=0)]
PositiveInt = Annotated[int, Field(gt=0)]
Probability = Annotated[float, Field(ge=0, le=1)]


class Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Clock(Strict):
    """Time (model-spec section 2)."""

    tick_minutes: PositiveFloat = 5.0
    hours_per_day: PositiveFloat = 24.66
    days_per_year: PositiveFloat = 668.6
    start_day: NonNegativeFloat = 0.0
    duration_days: PositiveFloat = 7.0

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
    """A full crew transition table whose rows sum to 1 (within ROW_SUM_TOLERANCE)."""
    problems = []
    for row in CREW_LOCATIONS:
        if row not in table:
            problems.append(f"row {row!r} is missing (rows: {', '.join(CREW_LOCATIONS)})")
            continue
        for col in CREW_LOCATIONS:
            if col not in table[row]:
                problems.append(f"entry {row}->{col} is missing")
        for col in table[row]:
            if col not in CREW_LOCATIONS:
                problems.append(f"unknown location {col!r} in row {row!r}")
        total = sum(table[row].values())
        if abs(total - 1.0) > ROW_SUM_TOLERANCE:
            problems.append(
                f"row {row!r} sums to {total:.6g} (expected 1 within {ROW_SUM_TOLERANCE:g})"
            )
    for row in table:
        if row not in CREW_LOCATIONS:
            problems.append(
                f"unknown location {row!r} (expected one of {', '.join(CREW_LOCATIONS)})"
            )
    if problems:
        raise ValueError("; ".join(problems))
    return {r: {c: float(table[r][c]) for c in CREW_LOCATIONS} for r in CREW_LOCATIONS}


class TransitionPrior(Strict):
    """Robustness: each crew member's table drawn per run from a Dirichlet per row,
    centred on the scenario's table, with this concentration (larger = closer)."""

    concentration: PositiveFloat = 100.0


class Crew(Strict):
    """Local crew location model (model-spec section 3)."""

    transitions: Transitions = Field(default_factory=lambda: copy.deepcopy(DEFAULT_TRANSITIONS))
    initial_location: Literal["sleeping", "habitat", "eva"] = "habitat"
    transition_prior: TransitionPrior | None = None

    _check = field_validator("transitions")(classmethod(lambda cls, v: check_transitions(v)))


class Ground(Strict):
    """Ground controller duty cycle (model-spec section 3)."""

    on_duty_hours: PositiveFloat = 8.0
    off_duty_hours: PositiveFloat = 12.0

    @property
    def cycle_hours(self) -> float:
        return self.on_duty_hours + self.off_duty_hours


class Humans(Strict):
    """State dynamics shared by crew and controllers (model-spec section 3)."""

    meal_mean_hours: PositiveFloat = 3.0
    stress_mean_hours: PositiveFloat = 4.0
    stress_decay_per_tick: NonNegativeFloat = 0.1
    stress_per_change: NonNegativeFloat = 1.0
    proficiency_start: PositiveFloat = 1.0
    proficiency_step: NonNegativeFloat = 0.1
    proficiency_cap: PositiveFloat | None = None


class ActorSpec(Strict):
    """One actor. Kind-specific fields left unset take the kind's defaults."""

    name: Annotated[str, Field(min_length=1)]
    kind: Literal["crew", "ground"]
    initial_location: Literal["sleeping", "habitat", "eva"] | None = None
    transitions: Transitions | None = None
    phase_hours: NonNegativeFloat | None = None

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
            raise ValueError("phase_hours applies to ground controllers only")
        return self


class SubtaskType(Strict):
    """A subtask type. The task-mode fields are ignored in periodic mode."""

    name: Annotated[str, Field(min_length=1)]
    duration_minutes: PositiveFloat = 30.0
    failure_probability: Probability = 0.2


class Failures(Strict):
    """How failures arise (model-spec section 4)."""

    mode: Literal["periodic", "tasks"] = "periodic"
    every_ticks: PositiveInt = 1
    robots: list[Annotated[str, Field(min_length=1)]] = Field(default_factory=lambda: ["Robot-1"])

    @field_validator("robots")
    @classmethod
    def _robots(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("at least one robot is needed")
        if len(set(v)) != len(v):
            raise ValueError("robot names must be unique")
        return v


IntRange = tuple[int, int]
FloatRange = tuple[float, float]


class Rewards(Strict):
    """The hidden reward model's population draw (model-spec section 5)."""

    population_seed: int = 1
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
            raise ValueError(f"expected [low, high] with 0 < low <= high, got [{lo}, {hi}]")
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
            raise ValueError("a feature is listed twice")
        return v


class PolicySpec(BaseModel):
    """A policy by registry name, an optional label, and constructor parameters."""

    model_config = ConfigDict(extra="allow", frozen=True)

    name: str
    label: str | None = None

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})

    @property
    def display(self) -> str:
        return self.label or self.name

    @model_validator(mode="after")
    def _known(self) -> PolicySpec:
        from policies import registry

        try:
            cls = registry.get(self.name)
        except registry.UnknownPolicyError:
            near = difflib.get_close_matches(self.name, registry.names(), n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise ValueError(
                f"unknown policy {self.name!r} ({hint}known: {', '.join(registry.names())})"
            ) from None
        accepted = registry.constructor_parameters(cls)
        for key in self.params:
            if key not in accepted:
                near = difflib.get_close_matches(key, list(accepted), n=1)
                hint = f"did you mean {near[0]!r}? " if near else ""
                raise ValueError(
                    f"policy {self.name!r} takes no parameter {key!r} "
                    f"({hint}it takes: {', '.join(accepted) or 'none'})"
                )
        return self


class Output(Strict):
    """Where and how results are written."""

    dir: str | None = None
    compress: bool = False
    trace_run: int | None = 0


class Analysis(Strict):
    """Which comparison the crossover statistic makes."""

    crossover_policy: str = "linucb_hybrid"
    crossover_reference: str = "informed_static"
    z: PositiveFloat = 5.0


class Sweep(Strict):
    """A factorial grid: each key a dotted field path, each value the list of values."""

    grid: dict[str, list[Any]]

    @field_validator("grid")
    @classmethod
    def _nonempty(cls, v: dict[str, list[Any]]) -> dict[str, list[Any]]:
        if not v:
            raise ValueError("the grid names no field")
        for path, values in v.items():
            if not values:
                raise ValueError(f"{path}: no values")
        return v


class Executor(Strict):
    """Where runs execute: local processes, or a Dask scheduler address."""

    dask: str | None = None


def _default_policies() -> list[PolicySpec]:
    return [
        PolicySpec(name=n)
        for n in ("random", "uninformed_static", "informed_static", "linucb_hybrid", "klempucb")
    ]


class Scenario(Strict):
    """A complete, validated scenario. Build with ``load_scenario`` or ``Scenario.from_dict``."""

    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    description: str = ""
    clock: Clock = Field(default_factory=Clock)
    actors: list[ActorSpec]
    subtasks: list[SubtaskType] = Field(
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
    policies: list[PolicySpec] = Field(default_factory=_default_policies)
    runs: PositiveInt = 20
    seed: int = 2018
    output: Output = Field(default_factory=Output)
    analysis: Analysis = Field(default_factory=Analysis)
    executor: Executor = Field(default_factory=Executor)
    sweep: Sweep | None = None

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
            if v <= 0:
                raise ValueError(f"expected a positive number of subtask types, got {v}")
            return [{"name": f"type-{i + 1}"} for i in range(v)]
        if isinstance(v, list):
            return [{"name": s} if isinstance(s, str) else s for s in v]
        return v

    @field_validator("actors")
    @classmethod
    def _unique_actors(cls, v: list[ActorSpec]) -> list[ActorSpec]:
        if not v:
            raise ValueError("no actors: at least one crew member or ground controller is needed")
        seen: set[str] = set()
        for a in v:
            if a.name in seen:
                raise ValueError(f"actor name {a.name!r} is used twice")
            seen.add(a.name)
        return v

    @field_validator("subtasks")
    @classmethod
    def _unique_subtasks(cls, v: list[SubtaskType]) -> list[SubtaskType]:
        if not v:
            raise ValueError("at least one subtask type is needed")
        names = [s.name for s in v]
        if len(set(names)) != len(names):
            raise ValueError("subtask type names must be unique")
        return v

    @field_validator("policies")
    @classmethod
    def _unique_labels(cls, v: list[PolicySpec]) -> list[PolicySpec]:
        if not v:
            raise ValueError("at least one policy is needed")
        labels = [p.display for p in v]
        for label in labels:
            if labels.count(label) > 1:
                raise ValueError(f"policy {label!r} appears twice: give each a distinct 'label'")
        return v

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


def expand_actors(v: Any) -> Any:
    """Accept ``{crew: 2, ground: [Earth-1, {...}]}`` or a list of actor mappings."""
    if not isinstance(v, dict):
        return v
    unknown = [k for k in v if k not in ("crew", "ground")]
    if unknown:
        raise ValueError(f"unknown actor kind(s) {unknown} (expected 'crew' and/or 'ground')")
    out: list[Any] = []
    for kind in ("crew", "ground"):
        entry = v.get(kind, 0)
        if isinstance(entry, bool):
            raise ValueError(f"{kind}: expected a count or a list of names")
        if isinstance(entry, int):
            if entry < 0:
                raise ValueError(f"{kind}: expected a count >= 0, got {entry}")
            prefix = "Crew" if kind == "crew" else "Ground"
            out.extend({"name": f"{prefix}-{i + 1}", "kind": kind} for i in range(entry))
        elif isinstance(entry, list):
            for item in entry:
                if isinstance(item, str):
                    out.append({"name": item, "kind": kind})
                elif isinstance(item, dict):
                    out.append({**item, "kind": kind})
                else:
                    raise ValueError(f"{kind}: expected names or mappings, got {item!r}")
        else:
            raise ValueError(f"{kind}: expected a count or a list of names")
    return out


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


class _NoDuplicatesLoader(yaml.SafeLoader):
    """Safe loader (no arbitrary objects) that also refuses duplicate keys."""


def _construct_mapping(loader: yaml.SafeLoader, node: yaml.MappingNode, deep: bool = False):
    seen: dict[Any, int] = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        if key in seen:
            raise yaml.constructor.ConstructorError(
                None,
                None,
                f"key {key!r} appears twice (first on line {seen[key] + 1})",
                key_node.start_mark,
            )
        seen[key] = key_node.start_mark.line
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


_NoDuplicatesLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping
)


def _line_map(node: yaml.Node | None, path: tuple = (), out: dict | None = None) -> dict:
    """Map each key path (tuple of keys / list indices) to its 1-based line."""
    out = {} if out is None else out
    if node is None:
        return out
    out.setdefault(path, node.start_mark.line + 1)
    if isinstance(node, yaml.MappingNode):
        for key_node, value_node in node.value:
            key = key_node.value
            out[(*path, key)] = key_node.start_mark.line + 1
            _line_map(value_node, (*path, key), out)
    elif isinstance(node, yaml.SequenceNode):
        for i, item in enumerate(node.value):
            _line_map(item, (*path, i), out)
    return out


def _read_yaml(path: Path) -> tuple[Any, dict]:
    source = str(path)
    if not path.exists():
        raise ScenarioError([Problem(source, None, "", "no such file")])
    if path.is_dir():
        raise ScenarioError([Problem(source, None, "", "is a folder, expected a YAML file")])
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError([Problem(source, None, "", f"cannot be read: {exc}")]) from None
    if not text.strip():
        raise ScenarioError(
            [Problem(source, None, "", "file is empty (expected a scenario mapping)")]
        )
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
        data = yaml.load(text, Loader=_NoDuplicatesLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        line = mark.line + 1 if mark else None
        what = exc.problem or "invalid YAML"
        if "could not determine a constructor" in str(exc):
            what = f"{what}: tags that build Python objects are not allowed in scenarios"
        raise ScenarioError([Problem(source, line, "", f"YAML error: {what}")]) from None
    except yaml.YAMLError as exc:
        raise ScenarioError([Problem(source, None, "", f"YAML error: {exc}")]) from None
    if not isinstance(data, dict):
        raise ScenarioError(
            [Problem(source, 1, "", f"expected a mapping of fields, got {type(data).__name__}")]
        )
    return data, _line_map(node)


def load_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """Read and validate a scenario file. ``overrides`` maps dotted paths to values.

    Raises ``ScenarioError`` with every problem found, each naming file, line and field.
    """
    path = Path(path)
    data, lines = _read_yaml(path)
    for dotted, value in (overrides or {}).items():
        set_path(data, dotted, value)
    return _validate(data, str(path), lines)


def _validate(data: dict[str, Any], source: str, lines: dict) -> Scenario:
    problems: list[Problem] = []
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        for err in exc.errors():
            problems.append(_problem(err, source, lines))
        scenario = None
    if scenario is not None and scenario.sweep is not None:
        for dotted, values in scenario.sweep.grid.items():
            problems.extend(_check_sweep_path(data, dotted, values, source, lines))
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
    return out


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


def _expected(err: dict) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind == "greater_than":
        return f"expected a number > {ctx.get('gt')}"
    if kind == "greater_than_equal":
        return f"expected a number >= {ctx.get('ge')}"
    if kind == "less_than_equal":
        return f"expected a number <= {ctx.get('le')}"
    if kind in ("int_type", "int_parsing", "int_from_float"):
        return "expected a whole number"
    if kind in ("float_type", "float_parsing"):
        return "expected a number"
    if kind in ("bool_type", "bool_parsing"):
        return "expected true or false"
    if kind in ("string_type",):
        return "expected text"
    if kind in ("list_type", "tuple_type"):
        return "expected a list"
    if kind in ("dict_type", "model_type", "model_attributes_type"):
        return "expected a mapping"
    if kind == "literal_error":
        return f"expected {ctx.get('expected')}"
    if kind == "missing":
        return "this field is required"
    return ""


def _problem(err: dict, source: str, lines: dict) -> Problem:
    loc = tuple(
        p for p in err["loc"] if not (isinstance(p, str) and ("[" in p or "function-" in p))
    )
    # pydantic adds union-member tags such as 'TransitionPrior' to loc; drop class names
    loc = tuple(p for p in loc if not (isinstance(p, str) and p[:1].isupper() and p not in lines))
    path = _dotted(loc)
    line = None
    for cut in range(len(loc), -1, -1):
        if loc[:cut] in lines:
            line = lines[loc[:cut]]
            break
    kind = err["type"]
    if kind == "extra_forbidden":
        owner = _model_for(loc)
        fields = list(owner.model_fields) if owner else []
        near = difflib.get_close_matches(str(loc[-1]), fields, n=1)
        hint = f"did you mean {near[0]!r}?" if near else f"known keys: {', '.join(fields)}"
        return Problem(source, line, path, f"unknown key ({hint})")
    msg = err["msg"]
    if msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    expected = _expected(err)
    if kind != "missing" and "input" in err and not isinstance(err["input"], dict | list):
        msg = f"{msg}, got {err['input']!r}"
    if expected and expected not in msg:
        msg = f"{msg} ({expected})"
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


def field_exists(dotted: str) -> bool:
    """Whether a dotted path names a scenario field (``actors.crew`` included)."""
    parts = dotted.split(".")
    if parts[0] == "actors" and len(parts) == 2 and parts[1] in ("crew", "ground"):
        return True
    model: Any = Scenario
    for i, part in enumerate(parts):
        fields = getattr(model, "model_fields", None)
        if fields is None or part not in fields:
            return False
        if i < len(parts) - 1:
            model = _first_model(fields[part].annotation)
            if model is None:
                return False
    return True


def _check_sweep_path(
    data: dict, dotted: str, values: list, source: str, lines: dict
) -> list[Problem]:
    line = lines.get(("sweep", "grid", dotted)) or lines.get(("sweep", "grid"))
    where = f"sweep.grid.{dotted}"
    if dotted.startswith(("sweep", "runs", "seed", "output", "executor")):
        return [Problem(source, line, where, "this field cannot be swept")]
    if not field_exists(dotted):
        parts = dotted.split(".")
        top = difflib.get_close_matches(parts[0], list(Scenario.model_fields), n=1)
        hint = f" (did you mean {top[0]!r}...?)" if top and top[0] != parts[0] else ""
        return [Problem(source, line, where, f"names no scenario field{hint}")]
    problems = []
    for value in values:
        cell = copy.deepcopy(data)
        cell.pop("sweep", None)
        if dotted.startswith("actors."):
            actors = cell.get("actors")
            if not isinstance(actors, dict):
                return [
                    Problem(
                        source,
                        line,
                        where,
                        "sweeping actor counts needs 'actors' as {crew: N, ground: M}",
                    )
                ]
        set_path(cell, dotted, value)
        try:
            Scenario.model_validate(cell)
        except ValidationError as exc:
            for err in exc.errors():
                p = _problem(err, source, lines)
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


def _slug(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, str) else value
    return "".join(ch if ch.isalnum() or ch in "-." else "_" for ch in text).strip("_") or "x"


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
    cells = []
    for combo in itertools.product(*(grid[k] for k in keys)):
        data = copy.deepcopy(scenario._source)
        data.pop("sweep", None)
        values = dict(zip(keys, combo, strict=True))
        for dotted, value in values.items():
            set_path(data, dotted, value)
        name = "__".join(f"{k.split('.')[-1]}={_slug(v)}" for k, v in values.items())
        data["name"] = scenario.name
        cells.append(Cell(name, values, _validate(data, f"{scenario.name} cell {name}", {})))
    return cells
