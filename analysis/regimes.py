"""Where each policy wins: per sweep cell, every policy's final value of the primary
metric (``analysis.primary``) with its 95% interval, the paired difference of each from
the reference with its interval, and the winner, or ``tie`` where the paired interval of
the best against the second best holds 0 (docs/ledger.md, "sweep.csv").

The cells of a sweep run the same worlds (the study's seed in every cell) and, within a
cell, every policy sees the same worlds run by run, so differences within a cell are
paired by run, as in paired.csv. Everything here starts from the per-run table
(``StudyDigest.runs``), never from a ledger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.digest import StudyDigest
from analysis.paired import choose_reference
from analysis.primary import PREDATES, Primary, choose_primary, with_tasks
from analysis.runs import t_interval
from analysis.sequential import Stop
from analysis.task_outcomes import read_completions
from ledger.contract import POLICY, RUN, SWEEP_RESULT_START, TIE

#: per policy, the column name is ``<stat>:<policy>`` (a colon is in no field path and
#: no policy name, so the two never mix)
POLICY_STATS = ("mean", "ci_low", "ci_high", "diff", "diff_ci_low", "diff_ci_high")


def policy_column(stat: str, policy: str) -> str:
    """The sweep.csv column of one policy's statistic (``mean:linucb_hybrid``)."""
    return f"{stat}:{policy}"


def _wide(runs: pd.DataFrame, column: str) -> pd.DataFrame:
    order = [str(p) for p in pd.unique(runs[POLICY].astype(str))]
    frame = runs[[RUN, column]].assign(**{POLICY: runs[POLICY].astype(str)})
    return frame.pivot(index=RUN, columns=POLICY, values=column)[order]


def _paired(a: pd.Series, b: pd.Series, level: float) -> tuple[float, float, float]:
    """Mean and t interval of ``a - b`` over the runs both have."""
    diff = (a - b).dropna().to_numpy(dtype=float)
    if len(diff) and not np.any(diff):
        return 0.0, 0.0, 0.0  # identical in every run: the interval is the point 0
    return t_interval(diff, level)


def cell_regime(
    runs: pd.DataFrame,
    primary: Primary,
    reference: str | None = None,
    compared: str | None = None,
    level: float = 0.95,
    sequential: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One cell's result columns of sweep.csv, from its per-run table.

    ``reference``: ``analysis.crossover_reference`` (else the best policy by the primary
    metric, ``analysis.paired.choose_reference``); ``compared``: the policy whose paired
    difference is the cell's ``difference`` (``analysis.crossover_policy``, else the
    best policy other than the reference). ``sequential``: the ``stop:`` rule
    (half_width, min_runs, block, relative): the runs the cell needed by that rule, in
    ``runs_needed`` and the columns after it (a cell the rule stopped: its runs).
    """
    m = primary.metric
    if m.column not in runs.columns:
        raise ValueError(f"the per-run table has no {m.column!r} column for {m.name}")
    wide = _wide(runs, m.column)
    names = list(wide.columns)
    ref, _ = choose_reference(runs, reference, primary)
    means = {p: float(wide[p].mean()) for p in names}
    ranked = sorted(names, key=lambda p: means[p], reverse=not m.lower_is_better)
    best = ranked[0]
    second = ranked[1] if len(ranked) > 1 else None
    winner = best
    margin = (math.nan, math.nan, math.nan)
    if second is not None:
        margin = _paired(wide[best], wide[second], level)
        low, high = margin[1], margin[2]
        # an interval holding 0 (or none at all: fewer than 2 runs) cannot tell them apart
        if not (low > 0 or high < 0):
            winner = TIE
    others = [p for p in ranked if p != ref]
    if compared is None or compared not in names or compared == ref:
        compared = others[0] if others else ref
    row: dict[str, Any] = {
        SWEEP_RESULT_START: m.name,
        "lower_is_better": m.lower_is_better,
        "runs": int(wide.notna().all(axis=1).sum()),
        "reference": ref,
        "compared": compared,
        "winner": winner,
        "best": best,
        "runner_up": second if second is not None else "",
        # the best minus the runner-up, paired by run: the interval that decides a tie
        "margin": margin[0],
        "margin_ci_low": margin[1],
        "margin_ci_high": margin[2],
    }
    diff = _paired(wide[compared], wide[ref], level) if compared != ref else (0.0, 0.0, 0.0)
    row["difference"], row["difference_ci_low"], row["difference_ci_high"] = diff
    if sequential is not None:
        row.update(_stop_columns(wide, reference, sequential, m.lower_is_better))
    for p in names:
        mean, low, high = t_interval(wide[p].dropna().to_numpy(dtype=float), level)
        row[policy_column("mean", p)] = mean
        row[policy_column("ci_low", p)] = low
        row[policy_column("ci_high", p)] = high
    for p in names:
        d = _paired(wide[p], wide[ref], level) if p != ref else (math.nan,) * 3
        row[policy_column("diff", p)] = d[0]
        row[policy_column("diff_ci_low", p)] = d[1]
        row[policy_column("diff_ci_high", p)] = d[2]
    return row


def cell_primary(
    folder: Path, digest: StudyDigest, setting: str | None
) -> tuple[Primary, pd.DataFrame]:
    """A study's (or sweep cell's) primary metric and its per-run table with tasks
    completed merged in where its tasks.csv gives them.

    ``PREDATES`` (the sweep's file as written names no ``analysis.primary``): the
    cell's own saved scenario, which is resolved, decides; only a cell saved before
    the field existed keeps regret."""
    if setting == PREDATES:
        setting = _saved_primary(folder)
    runs = digest.runs
    completions = None
    if digest.tasks is not None and folder.is_dir():
        completions = read_completions(
            folder, runs[RUN].astype(int).unique(), runs[POLICY].astype(str).unique()
        )[0]
    lead = choose_primary(setting, digest.tasks is not None, completions is not None)
    return lead, with_tasks(runs, completions)


def _saved_primary(folder: Path) -> str | None:
    """``analysis.primary`` of ``folder``'s saved (resolved) scenario; ``PREDATES``
    when it has none (a folder written before the field existed)."""
    import yaml

    from ledger.contract import RESOLVED_SCENARIO_FILE

    try:
        data = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return PREDATES
    block = data.get("analysis") if isinstance(data, dict) else None
    if not isinstance(block, dict) or "primary" not in block:
        return PREDATES
    return block["primary"]


def _stop_columns(
    wide: pd.DataFrame, reference: str | None, rule: dict[str, Any], lower_is_better: bool
) -> dict[str, Any]:
    """``runs_needed``, ``stop_reached``, ``stop_half_width``, ``stop_target`` of a cell."""
    stop = stop_of(wide, reference, rule, lower_is_better)
    return {
        "runs_needed": stop.runs,
        "stop_reached": stop.reached,
        "stop_half_width": stop.half_width,
        "stop_target": stop.target,
    }


def study_stop(
    runs: pd.DataFrame, primary: Primary, reference: str | None, rule: dict[str, Any]
) -> Stop:
    """Where the ``stop:`` rule stops a study, from its per-run table (a study that it
    stopped: at the runs it holds)."""
    m = primary.metric
    return stop_of(_wide(runs, m.column), reference, rule, m.lower_is_better)


def stop_of(
    wide: pd.DataFrame, reference: str | None, rule: dict[str, Any], lower_is_better: bool
) -> Stop:
    """The rule (``stop:``'s mapping) on runs x policies of the primary metric: every
    other policy's paired difference from the reference (``reference`` when the study
    runs it, else the best at each look), in run order: ``rule_stop``, the function that
    stops a study as it runs (``mission.study.stopping``)."""
    from analysis.sequential import rule_stop

    paired = wide.dropna().sort_index()  # run order: the rule's looks never see the future
    return rule_stop(
        paired.to_numpy(dtype=float),
        [str(p) for p in paired.columns],
        reference,
        lower_is_better,
        float(rule["half_width"]),
        int(rule.get("min_runs", 10)),
        int(rule.get("block", 10)),
        bool(rule.get("relative")),
    )


def read_sequential(folder: Path) -> dict[str, Any] | None:
    """The ``stop:`` rule of ``folder``'s saved scenario (a folder an earlier version
    wrote: its ``analysis.sequential``, which only reported), or None when not asked."""
    import yaml

    from ledger.contract import RESOLVED_SCENARIO_FILE

    try:
        data = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    if not isinstance(data, dict):
        return None
    rule = data.get("stop")
    if not isinstance(rule, dict):
        block = data.get("analysis")
        rule = block.get("sequential") if isinstance(block, dict) else None
    return rule if isinstance(rule, dict) and "half_width" in rule else None


def read_stops(folder: Any) -> dict[str, dict[str, Any]]:
    """study.json's ``stopped`` (``mission.study.stopping.record_stops``) (cell name, "" for a study without a sweep, -> its
    entry), or {} when the study had no ``stop`` or the file cannot be read."""
    import json
    from pathlib import Path

    from ledger.contract import MANIFEST_FILE

    try:
        data = json.loads((Path(folder) / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return {}
    stopped = data.get("stopped") if isinstance(data, dict) else None
    return stopped if isinstance(stopped, dict) else {}


def with_results(index: pd.DataFrame, results: pd.DataFrame) -> pd.DataFrame:
    """sweep.csv: the study's index of cells (cell, swept fields, counts), then the
    result columns of each cell (``results``: ``cell`` and ``cell_regime``'s columns;
    a cell without results keeps empty fields)."""
    from ledger.contract import CELL

    if not len(results):
        return index
    merged = index.merge(results, on=CELL, how="left", sort=False)
    return merged[[*index.columns, *[c for c in results.columns if c != CELL]]]


def regime_fields(index: pd.DataFrame) -> list[str]:
    """The swept fields of a sweep's index that take more than one value (the regime
    map's axes), in sweep.csv's order."""
    from analysis.labels import DERIVED_COLUMNS, META_COLUMNS

    return [
        c
        for c in index.columns
        if c not in META_COLUMNS and c not in DERIVED_COLUMNS and index[c].astype(str).nunique() > 1
    ]


# --------------------------------------------------------------------------- sensitivity

#: what to install for sensitivity.csv (an optional extra: SALib is not needed otherwise)
SENSITIVITY_HINT = "pip install 'mission-sim[sensitivity]'"
#: fewest sampled cells (per grid cell) the indices are estimated from: RBD-FAST's
#: estimate of a first-order index from fewer points is mostly its bias
MIN_SENSITIVITY_CELLS = 16
#: the bootstrap of the indices' intervals has its own fixed seed: the same sweep.csv
#: gives the same sensitivity.csv
_BOOTSTRAP_SEED = 20260


@dataclass(frozen=True)
class SweepDesign:
    """What the analysis needs of a sweep's design, read from its saved scenario."""

    design: str
    ranges: dict[str, tuple[float, float, bool]]  # field -> (low, high, log)
    grid: tuple[str, ...]
    # the stop: rule as written (an earlier version's analysis.sequential; None: not asked)
    sequential: dict[str, Any] | None = None


def read_design(folder: Path) -> SweepDesign | None:
    """The design of the sweep in ``folder`` (its top ``scenario.resolved.yaml``, the
    sweep as written), or None when it cannot be read."""
    import yaml

    from ledger.contract import RESOLVED_SCENARIO_FILE

    try:
        data = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text()) or {}
    except (OSError, yaml.YAMLError):
        return None
    sweep = data.get("sweep") if isinstance(data, dict) else None
    if not isinstance(sweep, dict):
        return None
    ranges = {}
    for field, r in (sweep.get("ranges") or {}).items():
        if isinstance(r, dict):
            ranges[str(field)] = (float(r["low"]), float(r["high"]), r.get("log") is True)
        elif isinstance(r, list) and len(r) == 2:
            ranges[str(field)] = (float(r[0]), float(r[1]), False)
    return SweepDesign(
        str(sweep.get("design", "grid")),
        ranges,
        tuple(map(str, sweep.get("grid") or {})),
        read_sequential(folder),
    )


def range_scales(folder: Path) -> dict[str, bool]:
    """Field -> whether the sweep sampled it on a log scale, for the fields of its
    ``sweep.ranges`` (``{}`` when it has none)."""
    design = read_design(folder)
    return {} if design is None else {f: r[2] for f, r in design.ranges.items()}


def sensitivity_table(table: pd.DataFrame, design: SweepDesign) -> tuple[pd.DataFrame | None, str]:
    """sensitivity.csv and a line saying what it holds (or why there is none).

    First-order Sobol indices of each sampled field (``sweep.ranges``) for each cell
    result (the paired ``difference`` and every ``mean:<policy>``), estimated by
    RBD-FAST (SALib's ``rbd_fast``, Plischke 2010; valid for any sample, so for the
    design's own Latin hypercube or Sobol points) with bootstrap 95% intervals; one
    block per grid cell when the design crosses a grid. Total-order indices need a
    design of their own (Saltelli's) and are not estimated.
    """
    from ledger.contract import SENSITIVITY_FILE

    if design.design not in ("lhs", "sobol") or not design.ranges:
        return None, (
            f"{SENSITIVITY_FILE}: not written: design {design.design!r} samples no ranges "
            "(sensitivity indices need sweep.design lhs or sobol)"
        )
    try:
        from SALib.analyze import rbd_fast
    except ImportError:
        return None, (
            f"{SENSITIVITY_FILE}: not written: SALib is not installed (expected it for "
            f"the indices: {SENSITIVITY_HINT})"
        )
    fields = [f for f in design.ranges if f in table.columns]
    outputs = ["difference", *[c for c in table.columns if str(c).startswith("mean:")]]
    groups = [g for g in design.grid if g in table.columns]
    blocks = (
        table.groupby([table[g].astype(str) for g in groups], sort=False)
        if groups
        else [((), table)]
    )
    rows = []
    smallest = len(table)
    for key, block in blocks:
        block = block.dropna(subset=[*fields, "difference"])
        smallest = min(smallest, len(block))
        if len(block) < MIN_SENSITIVITY_CELLS or not fields:
            continue
        x = block[fields].to_numpy(dtype=float)
        problem = {
            "num_vars": len(fields),
            "names": fields,
            "bounds": [list(design.ranges[f][:2]) for f in fields],
        }
        # harmonics: about one per 10 points (RBD-FAST's bias grows with them at small N)
        harmonics = max(2, min(10, len(block) // 10))
        key = key if isinstance(key, tuple) else (key,)
        for output in outputs:
            y = block[output].to_numpy(dtype=float)
            if not np.isfinite(y).all() or np.ptp(y) == 0:
                continue
            with np.errstate(all="ignore"):
                result = rbd_fast.analyze(problem, x, y, M=harmonics, seed=_BOOTSTRAP_SEED)
            for field, s1, conf in zip(fields, result["S1"], result["S1_conf"], strict=True):
                rows.append(
                    {
                        **dict(zip(groups, key, strict=True)),
                        "output": output,
                        "field": field,
                        "method": "rbd_fast",
                        "S1": float(s1),
                        "S1_conf": float(conf),
                        "cells": len(block),
                        "harmonics": harmonics,
                    }
                )
    if not rows:
        return None, (
            f"{SENSITIVITY_FILE}: not written: {smallest} sampled cells"
            f"{' per grid cell' if groups else ''} (expected at least {MIN_SENSITIVITY_CELLS} "
            "for RBD-FAST indices)"
        )
    return pd.DataFrame(rows), (
        f"{SENSITIVITY_FILE}: first-order Sobol indices (RBD-FAST, SALib) of "
        f"{', '.join(fields)} for the paired difference and each policy's mean"
    )
