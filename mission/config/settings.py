"""How a study is run and reported: the output folder, the crossover comparison,
the sweep grid, and the executor block kept only so that old files still read.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Any, Literal

from pydantic import field_validator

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


class Sweep(Strict):
    """A factorial grid: each key a dotted field path, each value the list of values."""

    grid: dict[str, list[Any]] = described("dotted field path -> list of values")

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
