"""The study's figures (6a-d, 5, 7, 8), outcomes over time, task-mode and drift figures,
and the sweep figures, from CSV results only.

Every figure is written as PNG and SVG; functions return the paths they wrote.
``write_figures`` writes every figure that applies to a result folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from analysis.contract import CELL, POLICY, RESOLVED_SCENARIO_FILE, RUN
from analysis.digest import StudyDigest, cell_digests, digest_frame, read_digest
from analysis.figures.common import LEVEL, Change, Styles, save
from analysis.figures.outcomes import (
    actor_share,
    change_rates,
    drift_changes,
    drift_regret,
    earth_actors,
    outcomes_over_time,
    task_outcomes,
    task_table,
    with_completions,
)
from analysis.figures.regret import (
    crossover_figure,
    cumulative_regret,
    regret_per_event,
    single_run,
    symlog_threshold,
)
from analysis.figures.sweep import (
    fit_tick_labels,
    overlaid_regret,
    ratio_interval,
    relative_regret,
    scaling,
    swept_quantity,
    tick_labels_overlap,
)
from analysis.figures.trace import actor_trace
from analysis.labels import cell_labels, label_styles
from analysis.load import is_sweep, load_trace, trace_file
from analysis.outcomes import read_completions
from analysis.paired import choose_reference, write_paired_figure
from analysis.stats import (
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    cell_crossover_row,
    crossover,
    relative_row,
    summary_table,
    varying_factors,
)

if TYPE_CHECKING:
    from analysis.report import Report

__all__ = [
    "LEVEL",
    "Change",
    "Styles",
    "actor_share",
    "actor_trace",
    "change_rates",
    "crossover_figure",
    "cumulative_regret",
    "drift_changes",
    "drift_regret",
    "earth_actors",
    "fit_tick_labels",
    "outcomes_over_time",
    "overlaid_regret",
    "policy_colour",
    "ratio_interval",
    "read_scenario",
    "regret_per_event",
    "relative_regret",
    "save",
    "scaling",
    "single_run",
    "swept_quantity",
    "symlog_threshold",
    "task_outcomes",
    "task_table",
    "tick_labels_overlap",
    "with_completions",
    "write_figures",
]


def policy_colour(policy: str, labels: list[str] | None = None) -> str:
    """The colour ``policy`` gets in a figure of ``labels`` (default: it alone)."""
    return label_styles(labels or [policy])[policy][0]


def read_scenario(folder: str | Path) -> dict:
    """A result folder's scenario.resolved.yaml as plain data ({} if absent or unreadable).

    Only read, never validated: an analyst's folder with a hand-edited file still
    gets its figures (without the drift marks or Earth share it cannot find).
    """
    import yaml

    try:
        data = yaml.safe_load((Path(folder) / RESOLVED_SCENARIO_FILE).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def study_figures(
    digest: StudyDigest,
    out: Path,
    cross,
    scenario: dict,
    result=None,
    pairs=None,
    completions: pd.DataFrame | None = None,
) -> list[Path]:
    """Every figure of one study from its digest (and its ANOVA and Tukey, if known;
    ``completions``: its checked tasks.csv, task mode only)."""
    styles = Styles([str(p) for p in digest.runs["policy"].cat.categories])
    changes = drift_changes(scenario)
    paths = cumulative_regret(digest.curves, out, cross, styles, changes=changes)
    if cross is not None:
        paths += crossover_figure(digest.curves, out, cross, styles)
    paths += regret_per_event(None, out, result, pairs, runs=digest.runs, styles=styles)
    paths += single_run(digest.first_run, out, styles=styles, changes=changes)
    width = digest.bin_hours
    if digest.bins is not None and len(digest.bins):
        paths += outcomes_over_time(digest.bins, width, out, styles, changes)
    if digest.actors is not None and len(digest.actors):
        paths += actor_share(digest.actors, width, out, changes)
    if digest.tasks is not None and len(digest.tasks):
        table = task_table(digest.tasks, digest.actor_runs, earth_actors(scenario))
        paths += task_outcomes(with_completions(table, completions), out, styles)
    if changes and digest.bins is not None and len(digest.bins):
        paths += drift_regret(digest.bins, width, changes, out, styles)
    return paths


def write_figures(
    result_dir: str | Path,
    out_dir: str | Path | None = None,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    ledger: pd.DataFrame | None = None,
    report: Report | None = None,
) -> list[Path]:
    """Write every figure that applies to a study or sweep folder (default: <dir>/figures).

    A study's ledger is read a group of runs at a time (``analysis.digest``);
    ``ledger`` (at least ``DIGEST_COLUMNS``): the same when the caller already has it
    in memory. ``report``: ``analyze``'s result for the same ledger, whose digest and
    tests are then reused rather than computed again. A sweep also gets each cell's
    study figures in ``<cell>/figures`` (for its page of the HTML report).
    """
    result_dir = Path(result_dir)
    out = Path(out_dir) if out_dir is not None else result_dir / "figures"
    scenario = read_scenario(result_dir) if result_dir.is_dir() else {}
    if is_sweep(result_dir):
        return _sweep_figures(result_dir, out, policy, reference, z, cells=out_dir is None)
    if report is not None and report.digest is not None:
        digest, result, pairs = report.digest, report.anova, report.tukey
    else:
        digest = digest_frame(ledger) if ledger is not None else read_digest(result_dir)
        result, pairs = None, None
    cross = report.crossover if report is not None else None
    if cross is None or (cross.policy, cross.reference, cross.z) != (policy, reference, z):
        cross = crossover(digest.curves, policy, reference, z)
    completions = (
        report.completions if report is not None else study_completions(result_dir, digest)
    )
    paths = study_figures(digest, out, cross, scenario, result, pairs, completions)
    # chosen as analyze() chooses it for paired.csv and the printed table, from this
    # call's reference (a report made for another pair is not reused for this one)
    paired_reference = choose_reference(digest.runs, reference)[0]
    paths += write_paired_figure(
        result_dir, digest.runs, paired_reference, name="paired", figures_dir=out
    )
    if result_dir.is_dir() and trace_file(result_dir) is not None:
        paths += actor_trace(load_trace(result_dir), out)
    return paths


def study_completions(folder: Path, digest: StudyDigest) -> pd.DataFrame | None:
    """A task-mode folder's checked tasks.csv (None: study mode, absent or damaged)."""
    if digest.tasks is None or not folder.is_dir():
        return None
    runs = digest.runs
    return read_completions(
        folder, runs[RUN].astype(int).unique(), runs[POLICY].astype(str).unique()
    )[0]


def _sweep_figures(
    result_dir: Path, out: Path, policy: str, reference: str, z: float, cells: bool
) -> list[Path]:
    rows, curves = [], []
    paths: list[Path] = []
    for cell, digest in cell_digests(result_dir):
        cross = crossover(digest.curves, policy, reference, z)
        row = cell_crossover_row(None, cell, policy, reference, z, curves=digest.curves)
        row.update(relative_row(summary_table(None, runs=digest.runs), policy, reference))
        row["ratio"], row["ratio_lo"], row["ratio_hi"] = ratio_interval(
            digest.runs, policy, reference
        )
        rows.append(row)
        curves.append(digest.curves)
        if cells:
            folder = result_dir / str(cell[CELL])
            paths += study_figures(
                digest,
                folder / "figures",
                cross,
                read_scenario(folder),
                completions=study_completions(folder, digest),
            )
    table = pd.DataFrame(rows)
    # A sweep over anything but the counts has nothing to plot against them.
    factors = varying_factors(table)
    if factors:
        paths += scaling(table, out, factors=factors)
    paths += relative_regret(table, out, policy, reference)
    labels = cell_labels(table, sep=", ")
    present = {str(p) for c in curves for p in c["policy"].unique()}
    pair = [p for p in (policy, reference) if p in present]
    if pair:
        paths += overlaid_regret(list(zip(labels, curves, strict=True)), out, pair, cells=table)
    paths += swept_quantity(table, out, policy, reference)
    return paths
