"""The study's figures (6a-d, 5, 7, 8), outcomes over time, task-mode and drift figures,
and the sweep figures, from CSV results only.

Every figure is written as PNG and SVG by a drawing function of ``outcomes``,
``regret``, ``sweep`` or ``trace`` (or ``analysis.paired``), which returns the paths it
wrote. ``write_figures`` writes every figure that applies to a result folder, handing
each drawing function to a ``analysis.figure_files.Drawer``. This package imports the
drawing modules (and matplotlib) only where it plans figures: ``report.html`` and the
statistics use ``analysis.figures.inputs`` without them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from analysis.digest import StudyDigest, cell_digests, digest_frame, read_digest
from analysis.figure_files import Drawer, save
from analysis.figures.inputs import (
    LEVEL,
    Change,
    Styles,
    change_rates,
    drift_changes,
    earth_actors,
    ratio_interval,
    read_scenario,
    task_table,
    with_completions,
)
from analysis.labels import cell_labels, label_styles
from analysis.paired import choose_reference, write_paired_figure
from analysis.primary import choose_primary, with_tasks
from analysis.stats import (
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    cell_crossover_row,
    crossover,
    relative_row,
    runs_only_row,
    summary_table,
    varying_factors,
)
from analysis.task_outcomes import read_completions
from ledger.contract import CELL, POLICY, RUN
from ledger.read import is_sweep, read_sweep_index, trace_file

if TYPE_CHECKING:
    from analysis.tables import Report

__all__ = [
    "LEVEL",
    "Change",
    "Styles",
    "change_rates",
    "draw_study_figures",
    "draw_test_figure",
    "draw_trace_figure",
    "drift_changes",
    "earth_actors",
    "policy_colour",
    "ratio_interval",
    "read_scenario",
    "save",
    "task_table",
    "with_completions",
    "write_figures",
]


def policy_colour(policy: str, labels: list[str] | None = None) -> str:
    """The colour ``policy`` gets in a figure of ``labels`` (default: it alone)."""
    return label_styles(labels or [policy])[policy][0]


def _digest_figures(
    drawer: Drawer,
    digest: StudyDigest,
    out: Path,
    cross,
    scenario: dict,
    completions: pd.DataFrame | None = None,
    min_runs: int | None = None,
) -> None:
    """Every figure of one study that its digest gives (all but ``draw_test_figure``'s;
    ``completions``: its checked tasks.csv, task mode only). None of a folder that kept
    runs only: each needs the per-event rows (``RUNS_ONLY_NOTE``)."""
    from analysis.figures import outcomes, regret

    if digest.runs_only:
        return

    styles = Styles([str(p) for p in digest.runs["policy"].cat.categories])
    changes = drift_changes(scenario)
    curves, width = digest.curves, digest.bin_hours
    drawer.draw(
        regret.cumulative_regret,
        curves=curves,
        out_dir=out,
        cross=cross,
        styles=styles,
        changes=changes,
        min_runs=min_runs,
    )
    # a pair with a policy absent from the study has no curves to draw: the empty
    # panel said only what the cumulative-regret figure already says
    if cross is not None and not cross.absent:
        drawer.draw(
            regret.crossover_figure,
            curves=curves,
            out_dir=out,
            cross=cross,
            styles=styles,
            min_runs=min_runs,
        )
    drawer.draw(
        regret.single_run, ledger=digest.first_run, out_dir=out, styles=styles, changes=changes
    )
    if digest.bins is not None and len(digest.bins):
        drawer.draw(
            outcomes.outcomes_over_time,
            bins=digest.bins,
            width=width,
            out_dir=out,
            styles=styles,
            changes=changes,
        )
    if digest.actors is not None and len(digest.actors):
        drawer.draw(
            outcomes.actor_share, actors=digest.actors, width=width, out_dir=out, changes=changes
        )
    if digest.tasks is not None and len(digest.tasks):
        table = task_table(digest.tasks, digest.actor_runs, earth_actors(scenario))
        table = with_completions(table, completions)
        drawer.draw(outcomes.task_outcomes, table=table, out_dir=out, styles=styles)
    if changes and digest.bins is not None and len(digest.bins):
        drawer.draw(
            outcomes.drift_regret,
            bins=digest.bins,
            width=width,
            changes=changes,
            out_dir=out,
            styles=styles,
        )


def draw_test_figure(
    drawer: Drawer, digest: StudyDigest, out: Path, result=None, pairs=None
) -> None:
    """Regret per event with the ANOVA and Tukey letters (computed when not given)."""
    from analysis.figures.regret import regret_per_event

    styles = Styles([str(p) for p in digest.runs["policy"].cat.categories])
    drawer.draw(
        regret_per_event,
        ledger=None,
        out_dir=out,
        result=result,
        pairs=pairs,
        runs=digest.runs,
        styles=styles,
    )


def draw_study_figures(
    drawer: Drawer,
    result_dir: str | Path,
    digest: StudyDigest,
    out: Path | None = None,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    cross=None,
    completions: pd.DataFrame | None = None,
    trace: bool = True,
    min_runs: int | None = None,
    primary: str | None = None,
) -> None:
    """Every figure of a study folder but ``draw_test_figure``'s, from its digest alone,
    so that they can be drawn while its tests are computed (``cross``: the crossover
    for this pair, ``completions``: its checked tasks.csv, if known; ``trace``: with
    ``draw_trace_figure``'s)."""
    result_dir = Path(result_dir)
    out = out if out is not None else result_dir / "figures"
    scenario = read_scenario(result_dir) if result_dir.is_dir() else {}
    if digest.runs_only:
        cross = None
    elif cross is None or (cross.policy, cross.reference, cross.z) != (policy, reference, z):
        cross = crossover(digest.curves, policy, reference, z, min_runs)
    if completions is None:
        completions = study_completions(result_dir, digest)
    _digest_figures(drawer, digest, out, cross, scenario, completions, min_runs)
    # chosen as analyze() chooses it for paired.csv and the printed table, from this
    # call's reference (a report made for another pair is not reused for this one)
    runs = with_tasks(digest.runs, completions)
    lead = choose_primary(primary, digest.tasks is not None, completions is not None)
    paired_reference = choose_reference(runs, reference, lead)[0]
    drawer.draw(
        write_paired_figure,
        folder=result_dir,
        runs=runs,
        reference=paired_reference,
        name="paired",
        figures_dir=out,
    )
    if trace:
        draw_trace_figure(drawer, result_dir, out)


def draw_trace_figure(drawer: Drawer, result_dir: str | Path, out: Path | None = None) -> None:
    """One actor's state over run 0, when the study folder has a trace file."""
    result_dir = Path(result_dir)
    if result_dir.is_dir() and trace_file(result_dir) is not None:
        out = out if out is not None else result_dir / "figures"
        from analysis.figures.trace import trace_figure

        drawer.draw(trace_figure, folder=result_dir, out_dir=out)


def write_figures(
    result_dir: str | Path,
    out_dir: str | Path | None = None,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    ledger: pd.DataFrame | None = None,
    report: Report | None = None,
    drawer: Drawer | None = None,
    min_runs: int | None = None,
    primary: str | None = None,
) -> list[Path]:
    """Write every figure that applies to a study or sweep folder (default: <dir>/figures).

    A study's ledger is read a group of runs at a time (``analysis.digest``);
    ``ledger`` (at least ``DIGEST_COLUMNS``): the same when the caller already has it
    in memory. ``report``: ``analyze``'s result for the same ledger, whose digest and
    tests are then reused rather than computed again. A sweep also gets each cell's
    study figures in ``<cell>/figures`` (for its page of the HTML report).
    ``drawer``: where the figures are drawn (``analysis.figure_files.Drawer``; default: one
    after the other in this process); either way this returns once all are written.
    """
    drawer = drawer if drawer is not None else Drawer()
    result_dir = Path(result_dir)
    out = Path(out_dir) if out_dir is not None else result_dir / "figures"
    if is_sweep(result_dir):
        _sweep_figures(
            drawer,
            result_dir,
            out,
            policy,
            reference,
            z,
            cells=out_dir is None,
            min_runs=min_runs,
            primary=primary,
        )
        return drawer.paths()
    if report is not None and report.digest is not None:
        digest, result, pairs = report.digest, report.anova, report.tukey
    else:
        digest = digest_frame(ledger) if ledger is not None else read_digest(result_dir)
        result, pairs = None, None
    cross = report.crossover if report is not None else None
    completions = report.completions if report is not None else None
    draw_study_figures(
        drawer,
        result_dir,
        digest,
        out,
        policy,
        reference,
        z,
        cross,
        completions,
        min_runs=min_runs,
        primary=primary,
    )
    draw_test_figure(drawer, digest, out, result, pairs)
    return drawer.paths()


def study_completions(folder: Path, digest: StudyDigest) -> pd.DataFrame | None:
    """A task-mode folder's checked tasks.csv (None: study mode, absent or damaged)."""
    if digest.tasks is None or not folder.is_dir():
        return None
    runs = digest.runs
    return read_completions(
        folder, runs[RUN].astype(int).unique(), runs[POLICY].astype(str).unique()
    )[0]


def _sweep_figures(
    drawer: Drawer,
    result_dir: Path,
    out: Path,
    policy: str,
    reference: str,
    z: float,
    cells: bool,
    min_runs: int | None = None,
    primary: str | None = None,
) -> None:
    from analysis.figures import regimes, sweep
    from analysis.regimes import (
        cell_primary,
        cell_regime,
        range_scales,
        regime_fields,
        with_results,
    )

    rows, curves, cell_regimes = [], [], []
    runs_only = False
    for cell, digest in cell_digests(result_dir):
        lead, runs_plus = cell_primary(result_dir / str(cell[CELL]), digest, primary)
        cell_regimes.append(
            {CELL: str(cell[CELL]), **cell_regime(runs_plus, lead, reference, policy)}
        )
        runs_only = runs_only or digest.runs_only
        if digest.runs_only:
            cross, row = None, runs_only_row(cell)
        else:
            cross = crossover(digest.curves, policy, reference, z, min_runs)
            row = cell_crossover_row(
                None, cell, policy, reference, z, curves=digest.curves, min_runs=min_runs
            )
        row.update(relative_row(summary_table(None, runs=digest.runs), policy, reference))
        row["ratio"], row["ratio_lo"], row["ratio_hi"] = ratio_interval(
            digest.runs, policy, reference
        )
        rows.append(row)
        if not digest.runs_only:
            curves.append(digest.curves)
        if cells:
            folder = result_dir / str(cell[CELL])
            completions = study_completions(folder, digest)
            _digest_figures(
                drawer,
                digest,
                folder / "figures",
                cross,
                read_scenario(folder),
                completions,
                min_runs,
            )
            draw_test_figure(drawer, digest, folder / "figures")
    table = pd.DataFrame(rows)
    # A sweep over anything but the counts has nothing to plot against them.
    # a cell that kept runs only has no crossover to fit nor curves to overlay
    factors = [] if runs_only else varying_factors(table)
    if factors:
        drawer.draw(sweep.scaling, cells=table, out_dir=out, factors=factors)
    drawer.draw(sweep.relative_regret, cells=table, out_dir=out, policy=policy, reference=reference)
    labels = cell_labels(table, sep=", ")
    present = {str(p) for c in curves for p in c["policy"].unique()}
    pair = [p for p in (policy, reference) if p in present]
    if pair and not runs_only:
        drawer.draw(
            sweep.overlaid_regret,
            curves=list(zip(labels, curves, strict=True)),
            out_dir=out,
            policies=pair,
            cells=table,
        )
    # a sweep that kept runs only has no crossover to draw (not "never crossed")
    shown = table.drop(columns=["crossover", "reason"]) if runs_only else table
    drawer.draw(sweep.swept_quantity, cells=shown, out_dir=out, policy=policy, reference=reference)
    index = read_sweep_index(result_dir)
    fields = regime_fields(index)
    if fields:
        drawer.draw(
            regimes.regimes,
            table=with_results(index, pd.DataFrame(cell_regimes)),
            out_dir=out,
            fields=fields,
            log_scales=range_scales(result_dir),
        )
