"""How a study is run and reported: the output folder, the crossover comparison,
the sweep grid, and the executor block kept only so that old files still read.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any, Literal

from pydantic import field_validator, model_validator

from ledger.contract import PARQUET_EXTRA_HINT
from mission.config.strict import (
    CELL_NAME,
    MAX_CELLS,
    MAX_RUNS,
    FieldIssues,
    Strict,
    bounded,
    bounded_int,
    described,
)


class Output(Strict):
    """Where and how results are written."""

    dir: str | None = described(
        "result folder below the current one ('null': 'results/<name>'; '--out' overrides)",
        default=None,
    )
    # a Parquet ledger is always compressed
    compress: bool = described("write 'ledger.csv.gz' instead of 'ledger.csv'", default=False)
    # csv by default: one pandas.read_csv reads it
    format: Literal["csv", "parquet"] = described(
        "ledger file format: 'csv' (ledger.csv, the default) or 'parquet' "
        "(ledger.parquet, written with pyarrow; --format overrides)",
        default="csv",
    )

    @field_validator("format")
    @classmethod
    def _installed(cls, v: str) -> str:
        # said at validate, not after hours of runs when the first part is written
        if v == "parquet" and importlib.util.find_spec("pyarrow") is None:
            raise ValueError(f"output.format 'parquet' {PARQUET_EXTRA_HINT}")
        return v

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

    trace_run: bounded_int(0, MAX_RUNS) | None = described(
        "the run whose every actor state is written to 'trace.csv' ('null': none)",
        default=0,
        unit="run index",
    )
    # a sweep of 64 cells x 100 runs keeps about 15 GB of per-event CSV: most designs
    # only ever read the per-run table
    keep: Literal["events", "runs"] = described(
        "what a study keeps: 'events' (the per-event ledger, with runs.csv and every "
        "figure) or 'runs' (runs.csv only, one row per policy and run: no per-event "
        "ledger, no per-event curves, crossover or figures; trace.csv still kept; "
        "study mode and CSV only)",
        default="events",
    )


class StopRule(Strict):
    """When a study, and each sweep cell, stops (docs/model.md section 12).

    At the first look, in run order, at which every paired difference of the primary
    metric from the reference is known to +-half_width (its 95% confidence sequence),
    or at ``runs``.
    """

    half_width: bounded(0.0, 1e12, lo_open=True) = described(
        "the half-width every paired difference of the primary metric from the reference "
        "must reach (its 95% confidence sequence)",
        unit="primary metric (relative: fraction of the reference's mean)",
    )
    # fewer runs estimate the standard deviation too roughly for the sequence's
    # coverage (docs/model.md section 12)
    min_runs: bounded_int(5, MAX_RUNS) = described(
        "the first look, after this many runs", default=10, unit="runs"
    )
    block: bounded_int(1, MAX_RUNS) = described("runs between looks", default=10, unit="runs")
    relative: bool = described(
        "half_width is a fraction of the absolute mean of the reference", default=False
    )


#: what ``analysis.sequential`` (which only reported where the rule stopped) was, read
#: from a study folder an earlier version wrote; a new scenario writes ``stop``
Sequential = StopRule


class Analysis(Strict):
    """Which comparison the crossover statistic makes."""

    crossover_policy: str = described(
        "the policy whose crossover is measured", default="linucb_hybrid"
    )
    crossover_reference: str = described(
        "the policy it is compared with", default="informed_static"
    )
    # a z-score: 100 standard errors is beyond any test
    z: bounded(0.0, 100.0, lo_open=True) = described(
        "half-width of the crossover's bands, in standard errors",
        default=5.0,
        unit="standard errors",
    )
    primary: Literal["regret", "reward", "tasks_completed"] | None = described(
        "the metric that answers the study's question: the summary is ranked by it and the "
        "paired table and the report lead with it; 'null': regret in study mode, "
        "tasks_completed in task mode (tasks_completed exists in task mode only)",
        default=None,
    )
    # per-event statistics over the events most runs reached: in task mode runs have
    # different numbers of events, and an event index a few runs reached has bands
    # as wide as its few runs make them
    min_runs_per_event: int | None = described(
        "fewest runs an event index must be reached by to enter the per-event statistics "
        "(the regret curves' bands, the crossover, the per-event ANOVA); 'null': half the "
        "runs and at least 5 (all of them with fewer than 5)",
        default=None,
        ge=1,
        le=10**9,
        unit="runs",
    )
    # kept so that a folder written when the rule only reported still resumes with its
    # fingerprint (mission.config.loading refuses it in a new scenario: use ``stop``)
    sequential: StopRule | None = described(
        "written by earlier versions, which only reported where the rule stopped; "
        "replaced by the top-level 'stop', which stops the study",
        default=None,
    )


#: the sweep designs: a full grid, a list of cells, and two samplers of ``ranges``
DESIGNS = ("grid", "list", "lhs", "sobol")


class SweepRange(Strict):
    """One sampled field's interval: ``[low, high]``, or this mapping with ``log: true``."""

    low: float = described("lowest value sampled")
    high: float = described("highest value sampled")
    log: bool = described(
        "sample the logarithm uniformly (both ends > 0): each decade as often", default=False
    )

    @model_validator(mode="before")
    @classmethod
    def _pair(cls, v: Any) -> Any:
        # [low, high] is the short form; anything else is read as the mapping
        if isinstance(v, list | tuple):
            if len(v) != 2 or not all(_is_number(x) for x in v):
                raise ValueError(
                    f"got {list(v)} (expected [low, high], two numbers, or "
                    "{low: L, high: H, log: true})"
                )
            return {"low": v[0], "high": v[1]}
        return v

    @model_validator(mode="after")
    def _ordered(self) -> SweepRange:
        if not (math.isfinite(self.low) and math.isfinite(self.high)):
            raise ValueError(
                f"got [{self.low:g}, {self.high:g}] (expected finite numbers low < high)"
            )
        if not self.low < self.high:
            raise ValueError(f"got [{self.low:g}, {self.high:g}] (expected low < high)")
        if self.log and self.low <= 0:
            raise ValueError(
                f"got low {self.low:g} with log: true (expected low > 0: a logarithmic "
                "range cannot reach 0 or below; use log: false, or a small positive low)"
            )
        return self


def _is_number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


class Sweep(Strict):
    """The cells of a sweep: a factorial grid, a list, or samples of ranges (docs/model.md)."""

    design: Literal["grid", "list", "lhs", "sobol"] = described(
        "'grid' every combination of grid values; 'list' the mappings in 'cells'; 'lhs' "
        "(Latin hypercube) or 'sobol' (scrambled Sobol points) 'samples' points of 'ranges', "
        "crossed with 'grid' if given; seeded from the study's seed",
        default="grid",
    )
    grid: dict[str, list[Any]] | None = described(
        "dotted field path -> list of values", default=None
    )
    cells: list[dict[str, Any]] | None = described(
        "design 'list': one mapping (dotted field path -> value) per cell", default=None
    )
    ranges: dict[str, SweepRange] | None = described(
        "designs 'lhs' and 'sobol': dotted field path -> [low, high] or {low, high, log}; "
        "whole-number fields take whole numbers",
        default=None,
    )
    samples: int | None = described(
        "designs 'lhs' and 'sobol': the number of sampled points (sobol: a power of 2)",
        default=None,
        ge=1,
        le=MAX_CELLS,
        unit="cells",
    )
    # a Latin hypercube leaves its columns' pairing to chance: at 64 points two fields
    # can correlate (regimes.yaml's crew and step: Spearman 0.29, every 4-crew cell a
    # fast learner's), which confounds them on the map; scipy's random-cd optimisation
    # permutes the strata to a low centred discrepancy (there 0.04 at most)
    optimization: Literal["random-cd"] | None = described(
        "design 'lhs': 'random-cd' pairs the strata to a low centred discrepancy "
        "(scipy.stats.qmc.LatinHypercube's optimization: the fields' correlations near 0); "
        "'null': the strata paired at random",
        default=None,
    )

    @field_validator("grid")
    @classmethod
    def _nonempty(cls, v: dict[str, list[Any]] | None) -> dict[str, list[Any]] | None:
        if v is None:
            return v
        if not v:
            raise ValueError("the grid names no field (expected field.path: [values, ...])")
        issues = [
            ((path,), "no values (expected a non-empty list)")
            for path, values in v.items()
            if not values
        ]
        if issues:
            raise FieldIssues(issues)
        return v

    @field_validator("cells")
    @classmethod
    def _cells(cls, v: list[dict[str, Any]] | None) -> list[dict[str, Any]] | None:
        if v is not None and not v:
            raise ValueError(
                "no cells (expected a list of mappings, field.path: value, one a cell)"
            )
        return v

    @model_validator(mode="after")
    def _design(self) -> Sweep:
        d = self.design
        sampled = d in ("lhs", "sobol")
        needs = {"grid": d == "grid", "cells": d == "list", "ranges": sampled}
        allowed = {"grid": d in ("grid", "lhs", "sobol"), "cells": d == "list"}
        allowed["ranges"] = allowed["samples"] = sampled
        allowed["optimization"] = d == "lhs"
        issues = []
        for name, needed in needs.items():
            if needed and getattr(self, name) is None:
                what = {
                    "grid": "field.path: [values, ...]",
                    "cells": "a list of mappings, field.path: value, one a cell",
                    "ranges": "field.path: [low, high]",
                }[name]
                issues.append(((name,), f"missing: design {d!r} needs it (expected {what})"))
        if sampled and self.samples is None:
            issues.append(
                (("samples",), f"missing: design {d!r} needs it (expected a count of cells)")
            )
        for name, ok in allowed.items():
            if not ok and getattr(self, name) is not None:
                users = {
                    "grid": "designs grid, lhs and sobol",
                    "cells": "design list",
                    "ranges": "designs lhs and sobol",
                    "samples": "designs lhs and sobol",
                    "optimization": "design lhs",
                }[name]
                hint = (
                    "; to sample ranges in each grid cell, set design: lhs or sobol"
                    if name == "ranges"
                    else ""
                )
                issues.append(
                    ((name,), f"not used by design {d!r} (expected it only with {users}{hint})")
                )
        if issues:
            raise FieldIssues(issues)
        if self.ranges is not None and not self.ranges:
            raise FieldIssues([(("ranges",), "names no field (expected field.path: [low, high])")])
        both = sorted(set(self.grid or {}) & set(self.ranges or {}))
        if both:
            raise FieldIssues(
                [
                    (
                        ("ranges", k),
                        "also in grid (expected each field in grid or ranges, not both)",
                    )
                    for k in both
                ]
            )
        if d == "sobol" and self.samples & (self.samples - 1):
            lo = 1 << (self.samples.bit_length() - 1)
            raise FieldIssues(
                [
                    (
                        ("samples",),
                        f"got {self.samples} (expected a power of 2 for design sobol, such as "
                        f"{lo} or {2 * lo}: Sobol points are balanced only in those; lhs takes "
                        "any number)",
                    )
                ]
            )
        grid_cells = math.prod(len(values) for values in (self.grid or {}).values())
        total = len(self.cells) if d == "list" else grid_cells * (self.samples or 1)
        if total > MAX_CELLS:
            # every cell is validated at load, and each is a study of its own
            where = {"grid": "grid", "list": "cells"}.get(d, "samples")
            raise FieldIssues(
                [((where,), f"got {total} cells (expected at most {MAX_CELLS} cells per sweep)")]
            )
        return self


class Executor(Strict):
    """Kept so that old files read; a scheduler is never chosen by a file.

    Connecting to a Dask scheduler runs and unpickles whatever it sends, so only the
    user may choose one: ``--scheduler`` or ``run_study(executor=...)``.
    """

    dask: str | None = described(
        "kept so that old files read; a scheduler is chosen with '--scheduler' only", default=None
    )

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
