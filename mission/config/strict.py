"""What every scenario model shares: the one ``Strict`` base, ``FieldIssues``, the
rule for names that reach a file, and the helpers and limits that bound numbers.

Everything here is a leaf: the other modules of ``mission.config`` import it, and
it imports none of them.
"""

from __future__ import annotations

import re
from typing import Annotated, Any

from pydantic import AfterValidator, BaseModel, BeforeValidator, ConfigDict, Field

from policies.registry import number_hint  # the one rule, for policy parameters too


class Strict(BaseModel):
    # Unknown keys are typos, a validated scenario never changes, and NaN or inf
    # would pass every bound: one policy for the scenario and all its blocks.
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class NamedSpec(BaseModel):
    """Something registered by name (a policy, a world process), with an optional
    ``label`` and its parameters as the mapping's other keys. Subclasses declare
    ``name`` and ``label`` with their own descriptions and check them against their
    registry."""

    # the other keys are the parameters, checked against the registered signature
    model_config = ConfigDict(extra="allow", frozen=True)

    name: str
    label: str | None = None

    @property
    def params(self) -> dict[str, Any]:
        return dict(self.model_extra or {})

    @property
    def display(self) -> str:
        """The label, else the name: what the ledger or the random stream is keyed by."""
        return self.label or self.name


class FieldIssues(ValueError):
    """A validator's problems, each at a sub-path of the field it checks.

    pydantic would report a validator's ``ValueError`` once, at the field; carrying
    ``(subpath, message)`` pairs lets every problem be reported at its own line.
    """

    def __init__(self, issues: list[tuple[tuple, str]]):
        self.issues = list(issues)
        super().__init__("; ".join(msg for _, msg in self.issues))


def refuse_repeats(names: list[str], message: str) -> None:
    """FieldIssues at every list position whose name appeared earlier in the list."""
    seen: set[str] = set()
    issues = []
    for i, name in enumerate(names):
        if name in seen:
            issues.append(((i,), message.format(name)))
        seen.add(name)
    if issues:
        raise FieldIssues(issues)


def describe(value: Any) -> str:
    """A value as an error message shows it: scalars as written, containers by kind."""
    if isinstance(value, dict):
        return "a mapping"
    if isinstance(value, list | tuple):
        return "a list"
    if value is None:
        return "nothing (null)"
    return repr(value)


def described(text: str, *, unit: str | None = None, **field: Any) -> Any:
    """A pydantic ``Field`` (``default=``, ``default_factory=``, bounds: ``**field``)
    with the one line that ``mission-sim schema`` and docs/scenarios.md show for it,
    and the unit of a number (``[unit]`` after the line; its own column in the page).

    Every field of a scenario model is declared with one, so that a new field is
    described where it is declared; tests/test_schema_docs.py fails on one without.
    """
    return Field(description=text, json_schema_extra={"unit": unit} if unit else None, **field)


# --------------------------------------------------------------------------------------
# names that reach a file

#: the longest name: a ledger column of names stays narrow, a sweep folder short
NAME_MAX = 64
#: every name that reaches a file (actors, subtasks, robots, policy labels, goals,
#: tasks, the scenario): written unquoted into CSV ledgers and into folder names
# The first character is a letter or '_': never a digit, '.', '-' or '+', which is
# how every number pandas would parse begins (1, .5, -inf, +1e3).
NAME_PATTERN = re.compile(rf"[A-Za-z_][A-Za-z0-9_.-]{{0,{NAME_MAX - 1}}}")
NAME_RULE = (
    f"a name of 1 to {NAME_MAX} characters starting with a letter or '_'; "
    "allowed characters: letters A-Z a-z, digits 0-9, '_', '.', '-'"
)
#: names pandas.read_csv turns into a missing value, a number or a boolean (compared
#: case-insensitively): a column holding only such a name would not read back as text
RESERVED_NAMES = frozenset({"na", "nan", "null", "none", "nat", "true", "false", "inf", "infinity"})


def check_name(value: str) -> str:
    """``value`` if it is a safe name (``NAME_PATTERN``, not reserved); else ValueError."""
    if not isinstance(value, str) or NAME_PATTERN.fullmatch(value) is None:
        raise ValueError(f"got {value!r} (expected {NAME_RULE})")
    if value.casefold() in RESERVED_NAMES:
        raise ValueError(
            f"got {value!r} (expected a name pandas reads back as text, not one of "
            f"{', '.join(sorted(RESERVED_NAMES))} in any case; {NAME_RULE})"
        )
    return value


#: what a cell folder name may be: one path component, never absolute, never ``..``
CELL_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+=-]*")
#: the longest cell folder name (file systems allow 255 bytes per component)
CELL_NAME_MAX = 200

Name = Annotated[str, AfterValidator(check_name)]


#: seeds: numpy's SeedSequence takes non-negative integers; below 2^63 a seed also
#: fits the int64 column a ledger or manifest is read back into
SEED_MAX = 2**63 - 1


def bound_text(bound: Any) -> str:
    """A bound as messages write it: whole floats without ``.0``, the seed limit as
    ``2**63 - 1`` rather than 19 digits."""
    if bound == SEED_MAX:
        return "2**63 - 1"
    if isinstance(bound, float) and bound.is_integer() and abs(bound) < 1e16:
        return str(int(bound))
    return f"{bound:.6g}" if isinstance(bound, float) else str(bound)


def _range_text(lo: float, hi: float, lo_open: bool, kind: str) -> str:
    return f"{kind} {'>' if lo_open else '>='} {bound_text(lo)} and <= {bound_text(hi)}"


def _plain_number(expected: str, whole: bool):
    def check(value: object) -> object:
        # YAML's true/false would pass as 1/0: a typo, never a count or a duration
        if isinstance(value, bool):
            raise ValueError(f"got {str(value).lower()} (expected {expected})")
        # pydantic would read "7" as 7 and 6.0 as 6: a number is taken only as written
        if isinstance(value, str) or (whole and isinstance(value, float)):
            raise ValueError(f"got {value!r} (expected {expected}{number_hint(value, whole)})")
        return value

    return BeforeValidator(check)


def bounded(lo: float, hi: float, *, lo_open: bool = False) -> object:
    """A finite float in ``[lo, hi]`` (``(lo, hi]`` with ``lo_open``)."""
    low = {"gt": lo} if lo_open else {"ge": lo}
    expected = _range_text(lo, hi, lo_open, "a finite number")
    return Annotated[
        float, _plain_number(expected, False), Field(le=hi, allow_inf_nan=False, **low)
    ]


def bounded_int(lo: int, hi: int) -> object:
    """A whole number in ``[lo, hi]``."""
    expected = _range_text(lo, hi, False, "a whole number")
    return Annotated[int, _plain_number(expected, True), Field(ge=lo, le=hi)]


# Bounds of every number (docs/model.md "Bounds"): physical limits far beyond any
# mission studied, chosen so that every loop of a run (ticks, events, actors,
# subtask types, policies) has a finite, small count.
#: a subtask, a help, a schedule offset: at most a year (in minutes/hours)
MINUTES_MAX = 525_600.0
HOURS_MAX = 8_760.0
#: a sol or synodic period in days, an orbit radius in AU, a cost factor
DAYS_MAX = 100_000.0
AU_MAX = 100.0
FACTOR_MAX = 1e6

PositiveFloat = bounded(0.0, FACTOR_MAX, lo_open=True)
NonNegativeFloat = bounded(0.0, FACTOR_MAX)
Probability = bounded(0.0, 1.0)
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
