"""Sweeps: a scenario's design (a factorial grid, a list, sampled ranges) expanded
into cells, each a validated scenario with a folder name (slug) that is safe, short
and distinct on every file system, and stable so that existing sweep folders still
resume.
"""

from __future__ import annotations

import copy
import itertools
import json
import math
import re
from dataclasses import dataclass
from typing import Any

import numpy as np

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
    """The cells of a scenario's ``sweep`` block (``sweep.design``), one ``Cell`` each.

    Without a sweep, one cell named ``""`` (the scenario itself). A grid's cells are
    ordered with the first grid key varying slowest and named by their values, as
    they always were; a list's cells in its order, named by their values; sampled
    cells ``sample-NNN`` (after their grid cell's name when crossed with a grid).
    Every cell has the study's seed: the cells share their worlds (common random
    numbers), and only the swept fields differ.
    """
    if scenario.sweep is None:
        return [Cell("", {}, scenario)]
    sweep = scenario.sweep
    if sweep.design == "list":
        points = _list_points(sweep.cells or [])
    else:
        points = _grid_points(sweep.grid or {})
        if sweep.design in ("lhs", "sobol"):
            samples = sample_ranges(scenario)
            width = len(str(len(samples) - 1))
            points = [
                ("__".join(p for p in (name, f"sample-{j:0{width}d}") if p), {**values, **s})
                for name, values in points
                for j, s in enumerate(samples)
            ]
    cells = []
    seen: set[str] = set()
    for n, (name, values) in enumerate(points):
        data = copy.deepcopy(scenario._source)
        data.pop("sweep", None)
        for dotted, value in values.items():
            set_path(data, dotted, value)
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


def _field_slug(dotted: str) -> str:
    return _slug_text(dotted.split(".")[-1]) or "x"


def _grid_points(grid: dict[str, list[Any]]) -> list[tuple[str, dict[str, Any]]]:
    """(name, values) of every grid combination; one unnamed point for no grid."""
    keys = list(grid)
    slugs = {k: grid_slugs(grid[k]) for k in keys}
    points = []
    # Indices rather than values: the same value may appear twice in a key's list.
    for combo in itertools.product(*(range(len(grid[k])) for k in keys)):
        values = {k: grid[k][i] for k, i in zip(keys, combo, strict=True)}
        name = "__".join(
            f"{_field_slug(k)}={slugs[k][i]}" for k, i in zip(keys, combo, strict=True)
        )
        points.append((name, values))
    return points


def _list_points(cells: list[dict[str, Any]]) -> list[tuple[str, dict[str, Any]]]:
    """(name, values) of each listed cell, named by its values (``base``: no field set)."""
    points = []
    for n, values in enumerate(cells):
        slugs = [value_slug(v) for v in values.values()]
        if any(len(s) > _SLUG_MAX for s in slugs):
            name = f"cell-{n}"
        else:
            name = "__".join(f"{_field_slug(k)}={s}" for k, s in zip(values, slugs, strict=True))
        points.append((name or "base", dict(values)))
    return points


#: the design's own random stream, apart from every stream of the runs (which the
#: study's seed also roots): a design never shifts a run's draws
_DESIGN_STREAM = 0x5EED_DE51


def unit_samples(
    design: str, dims: int, n: int, seed: int, optimization: str | None = None
) -> np.ndarray:
    """``n`` points in ``[0, 1)^dims`` of a Latin hypercube (its strata paired by
    ``optimization``, scipy's, or at random) or a scrambled Sobol sequence
    (``scipy.stats.qmc``), the same for the same seed."""
    from scipy.stats import qmc

    rng = np.random.default_rng(np.random.SeedSequence([seed, _DESIGN_STREAM]))
    kind = {"lhs": qmc.LatinHypercube, "sobol": qmc.Sobol}[design]
    options = {"optimization": optimization} if optimization is not None else {}
    try:
        sampler = kind(d=dims, rng=rng, **options)
    except TypeError:  # scipy before 1.15 names it seed
        sampler = kind(d=dims, seed=rng, **options)
    return sampler.random(n)


#: sampled floats keep this many significant digits: folder files and sweep.csv stay
#: readable, and the design moves by less than a part in a million
_SAMPLE_DIGITS = 6


def range_value(u: float, low: float, high: float, log: bool, integer: bool) -> int | float:
    """The point ``u`` of ``[0, 1)`` on one range: linear or logarithmic; a whole-number
    field takes each whole number of ``[low, high]`` equally often (linear) or the
    nearest one (logarithmic)."""
    if integer and not log:
        lo, hi = math.ceil(low), math.floor(high)
        return int(min(hi, lo + math.floor(u * (hi - lo + 1))))
    value = (
        math.exp(math.log(low) + u * (math.log(high) - math.log(low)))
        if log
        else (low + u * (high - low))
    )
    if integer:
        return int(min(math.floor(high), max(math.ceil(low), round(value))))
    return float(f"{value:.{_SAMPLE_DIGITS}g}")


def sample_ranges(scenario: Scenario) -> list[dict[str, Any]]:
    """The sampled points of ``sweep.ranges`` (``lhs`` or ``sobol``), field -> value."""
    from mission.config.scenario import field_is_integer

    sweep = scenario.sweep
    assert sweep is not None and sweep.ranges and sweep.samples
    keys = list(sweep.ranges)
    unit = unit_samples(sweep.design, len(keys), sweep.samples, scenario.seed, sweep.optimization)
    integer = {k: field_is_integer(k) for k in keys}
    return [
        {
            k: range_value(float(u), r.low, r.high, r.log, integer[k])
            for k, r, u in zip(keys, sweep.ranges.values(), row, strict=True)
        }
        for row in unit
    ]
