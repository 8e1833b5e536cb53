"""Sweeps: a scenario's factorial grid expanded into cells, each a validated
scenario with a folder name (slug) that is safe, short and distinct on every
file system, and stable so that existing sweep folders still resume.
"""

from __future__ import annotations

import copy
import itertools
import json
import re
from dataclasses import dataclass
from typing import Any

from mission.config.paths import set_path
from mission.config.scenario import Scenario, validate_data
from mission.config.strict import CELL_NAME, CELL_NAME_MAX


@dataclass(frozen=True, slots=True)
class Cell:
    """One point of a sweep grid: its folder name, swept values and scenario."""

    name: str
    values: dict[str, Any]
    scenario: Scenario


# Longest slug of one swept value before the cell name uses its grid index instead:
# folder names stay readable in a shell and well under path-length limits.
_SLUG_MAX = 40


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


def value_slug(value: Any) -> str:
    """Folder-name text of one swept value.

    Scalars keep the text they always had (existing sweep folders still resume);
    ``{}`` is ``default`` (the scenario's own values), a mapping ``key-value`` pairs
    and a list its elements, both joined by ``+``.
    """
    if isinstance(value, dict | list):
        return _slug_part(value) or "x"
    text = json.dumps(value) if not isinstance(value, str) else value
    return _ascii_safe(text, "-.").strip("_") or "x"


def grid_slugs(values: list[Any]) -> list[str]:
    """One distinct, short slug per value of one grid key.

    A slug longer than ``_SLUG_MAX`` becomes the value's grid index (``v0``, ``v1``;
    sweep.csv still holds the full value); two values with the same slug get their
    index appended so their cells never share a folder.
    """
    slugs = [value_slug(v) for v in values]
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
    if scenario.sweep is None:
        return [Cell("", {}, scenario)]
    grid = scenario.sweep.grid
    keys = list(grid)
    slugs = {k: grid_slugs(grid[k]) for k in keys}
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
        cells.append(Cell(name, values, validate_data(data, f"{scenario.name} cell {name}", {})))
    return cells
