"""The humans a robot may ask: crew locations and their Markov chain, ground duty
shifts, the shared state dynamics, and the actor list with its shorthands
(``actors: {crew: 2, ground: [Earth-1, {...}]}``), model-spec section 3.
"""

from __future__ import annotations

import copy
import difflib
from typing import Any, Literal

from pydantic import field_validator, model_validator

from mission.config.strict import (
    HOURS_MAX,
    MAX_ACTORS,
    FieldIssues,
    Name,
    NonNegativeFloat,
    PositiveFloat,
    Probability,
    Strict,
    bounded,
    describe,
    described,
    number_hint,
)

CREW_LOCATIONS = ("sleeping", "habitat", "eva")
GROUND_LOCATIONS = ("on_duty", "off_duty")
ROW_SUM_TOLERANCE = 1e-6

DEFAULT_TRANSITIONS = {
    "sleeping": {"sleeping": 0.99, "habitat": 0.01, "eva": 0.0},
    "habitat": {"sleeping": 0.01, "habitat": 0.98, "eva": 0.01},
    "eva": {"sleeping": 0.0, "habitat": 0.03, "eva": 0.97},
}

#: a human's mean time between meals or stress events, a shift: at least 36 seconds
#: (events per run stay bounded); a huge mean means never (tests switch meals off so)
HUMAN_HOURS_MAX = 1e12
HumanHours = bounded(0.01, HUMAN_HOURS_MAX)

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

    concentration: bounded(0.0, 1e9, lo_open=True) = described(
        "Dirichlet concentration 'kappa'", default=100.0, unit="Dirichlet concentration"
    )


class Crew(Strict):
    """Local crew location model (model-spec section 3)."""

    transitions: Transitions = described(
        "rows must sum to 1 (within 1e-6); every entry in [0, 1]",
        default_factory=lambda: copy.deepcopy(DEFAULT_TRANSITIONS),
        unit="probability per tick",
    )
    initial_location: Literal["sleeping", "habitat", "eva"] = described(
        "where crew are at t = 0", default="habitat"
    )
    transition_prior: TransitionPrior | None = described(
        "robustness: draw each crew member's table per run (below)", default=None
    )

    _check = field_validator("transitions")(classmethod(lambda cls, v: check_transitions(v)))


class Ground(Strict):
    """Ground controller duty cycle (model-spec section 3)."""

    on_duty_hours: HumanHours = described("length of a shift on duty", default=8.0, unit="hours")
    off_duty_hours: HumanHours = described(
        "length of the break between shifts", default=12.0, unit="hours"
    )

    @property
    def cycle_hours(self) -> float:
        return self.on_duty_hours + self.off_duty_hours


class Humans(Strict):
    """State dynamics shared by crew and controllers (model-spec section 3)."""

    meal_mean_hours: HumanHours = described("mean gap between meals", default=3.0, unit="hours")
    stress_mean_hours: HumanHours = described(
        "mean gap between stress events", default=4.0, unit="hours"
    )
    stress_decay_per_tick: NonNegativeFloat = described(
        "stress lost per tick", default=0.1, unit="stress units per tick"
    )
    stress_per_change: NonNegativeFloat = described(
        "stress added at each change or stress event", default=1.0, unit="stress units"
    )
    proficiency_start: PositiveFloat = described(
        "every proficiency at the start of a run", default=1.0, unit="factor"
    )
    proficiency_step: NonNegativeFloat = described(
        "proficiency gained per assignment", default=0.1, unit="factor per assignment"
    )
    proficiency_cap: PositiveFloat | None = described(
        "upper limit of proficiency ('null': none)", default=None, unit="factor"
    )


class ActorSpec(Strict):
    """One actor. Kind-specific fields left unset take the kind's defaults."""

    name: Name = described("a name (letters, digits, '_', '.', '-'; starts with a letter or '_')")
    kind: Literal["crew", "ground"] = described("'crew' or 'ground'")
    initial_location: Literal["sleeping", "habitat", "eva"] | None = described(
        "crew only: overrides 'crew.initial_location'", default=None
    )
    transitions: Transitions | None = described(
        "crew only: overrides 'crew.transitions' (same shape)", default=None
    )
    phase_hours: bounded(0.0, HOURS_MAX) | None = described(
        "ground only: position in the duty cycle at t = 0; 'null' draws it",
        default=None,
        unit="hours",
    )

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


def expand_actors(v: Any) -> Any:
    """Accept ``{crew: 2, ground: [Earth-1, {...}]}`` or a list of actor mappings."""
    return actors_with_origins(v)[0]


def actors_with_origins(v: Any) -> tuple[Any, list[tuple]]:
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
            hint = number_hint(entry, whole=True)
            issues.append(((kind,), f"got {describe(entry)} ({expected}{hint})"))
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
                        ((kind, i), f"got {describe(item)} (expected a name or a mapping)")
                    )
                    continue
                origins.append((kind, i))
    if issues:
        raise FieldIssues(issues)
    return out, origins
