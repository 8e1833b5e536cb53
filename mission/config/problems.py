"""Problems of a scenario file, each as ``FILE:LINE: field.path: what was wrong
(what was expected)``: the ``Problem`` and ``ScenarioError`` types, and the
translation of pydantic's errors into problems at the lines the analyst wrote.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from pydantic import BaseModel

from mission.config.paths import dotted, model_at
from mission.config.strict import FieldIssues, bound_text, describe


@dataclass(frozen=True, slots=True)
class Problem:
    """One thing wrong with a scenario file."""

    file: str
    line: int | None
    path: str
    message: str
    #: 1-based, where it helps (a YAML syntax error); FILE:LINE:COLUMN then
    column: int | None = None

    def __str__(self) -> str:
        where = f"{self.file}:{self.line}" if self.line else self.file
        if self.line and self.column:
            where += f":{self.column}"
        return f"{where}: {self.path}: {self.message}" if self.path else f"{where}: {self.message}"


class ScenarioError(Exception):
    """A scenario could not be read or validated; ``problems`` lists every reason."""

    def __init__(self, problems: Iterable[Problem]):
        self.problems = list(problems)
        super().__init__("\n".join(str(p) for p in self.problems))


# YAML tags a scenario may use: plain data only. Anything else (``!!python/object``,


def dedupe(problems: list[Problem]) -> list[Problem]:
    seen, out = set(), []
    for p in problems:
        if str(p) not in seen:
            seen.add(str(p))
            out.append(p)
    # file order: the analyst reads them top to bottom; stable within a line
    return sorted(out, key=lambda p: p.line or 0)


def _number_kind(bound: Any) -> str:
    return (
        "a whole number" if isinstance(bound, int) and not isinstance(bound, bool) else "a number"
    )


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


def _field_range(root: type[BaseModel], loc: tuple) -> str | None:
    """ "a number > 0 and <= 1440" for the numeric field at ``loc``, from its bounds."""
    if not loc:
        return None
    owner = model_at(root, loc)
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
                parts.append(f"{sign} {bound_text(value)}")
    if not parts:
        return None
    kind = "a whole number" if whole else "a finite number"
    return f"expected {kind} {' and '.join(parts)}"


def _expected(root: type[BaseModel], err: dict, loc: tuple = ()) -> str:
    kind = err["type"]
    ctx = err.get("ctx") or {}
    if kind in _NUMBER_ERRORS:
        ranged = _field_range(root, loc)
        if ranged is not None:
            return ranged
    if kind == "int_parsing_size":
        return "expected a whole number of at most 19 digits"
    if kind == "greater_than":
        return f"expected {_number_kind(ctx.get('gt'))} > {bound_text(ctx.get('gt'))}"
    if kind == "greater_than_equal":
        return f"expected {_number_kind(ctx.get('ge'))} >= {bound_text(ctx.get('ge'))}"
    if kind == "less_than_equal":
        return f"expected {_number_kind(ctx.get('le'))} <= {bound_text(ctx.get('le'))}"
    if kind == "less_than":
        return f"expected {_number_kind(ctx.get('lt'))} < {bound_text(ctx.get('lt'))}"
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
    if kind == "too_long":
        return f"expected at most {ctx.get('max_length'):,} item(s)"
    if kind == "too_short":
        return f"expected at least {ctx.get('min_length'):,} item(s)"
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


def problems_from_error(
    root: type[BaseModel], err: dict, source: str, lines: dict, origins: list[tuple]
) -> list[Problem]:
    """One pydantic error as one or more ``Problem`` s at the right YAML lines."""
    error = (err.get("ctx") or {}).get("error")
    if isinstance(error, FieldIssues):
        base = tuple(err["loc"])
        out = []
        for sub, message in error.issues:
            loc = _clean_loc((*base, *sub), origins)
            out.append(Problem(source, _line_for(loc, lines), dotted(loc), message))
        return out
    return [_problem(root, err, source, lines, origins)]


def _problem(
    root: type[BaseModel], err: dict, source: str, lines: dict, origins: list[tuple] | None = None
) -> Problem:
    loc = _clean_loc(tuple(err["loc"]), origins or [])
    path = dotted(loc)
    line = _line_for(loc, lines)
    kind = err["type"]
    if kind == "extra_forbidden":
        owner = model_at(root, _clean_loc(tuple(err["loc"]), []))
        fields = list(owner.model_fields) if owner else []
        near = difflib.get_close_matches(str(loc[-1]), fields, n=1)
        hint = f"did you mean {near[0]!r}?" if near else f"expected one of: {', '.join(fields)}"
        return Problem(source, line, path, f"unknown key {loc[-1]!r} ({hint})")
    if kind == "missing":
        return Problem(source, line, path, "missing (this field is required)")
    expected = _expected(root, err, loc)
    msg = err["msg"]
    if msg.startswith("Value error, "):
        return Problem(source, line, path, msg[len("Value error, ") :])
    if expected:
        got = describe(err.get("input"))
        if kind in ("too_short", "too_long") and "actual_length" in (err.get("ctx") or {}):
            got = f"{err['ctx']['actual_length']:,} items"
        return Problem(source, line, path, f"got {got} ({expected})")
    if "input" in err:
        msg = f"{msg}, got {describe(err['input'])}"
    return Problem(source, line, path, msg)
