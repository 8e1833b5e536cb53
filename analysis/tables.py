"""Analyse a result folder (study or sweep): its statistics files and the ``Report``
(printed by ``analysis.report_text``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from analysis.digest import StudyDigest, cell_digests, digest_frame, read_digest
from analysis.oneway import anova_per_event, lag1_autocorrelation
from analysis.paired import choose_reference, paired_csv, paired_table
from analysis.primary import Primary, choose_primary, rank_by, with_tasks
from analysis.regimes import (
    cell_primary,
    cell_regime,
    read_design,
    read_sequential,
    read_stops,
    sensitivity_table,
    study_stop,
    with_results,
)
from analysis.runs import run_rows
from analysis.sequential import Stop
from analysis.stats import (
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    AnovaResult,
    Crossover,
    ReachedCurves,
    ScalingFit,
    anova,
    cell_crossover_row,
    compact_letters,
    crossover,
    crossover_on_hours,
    reached_curves,
    relative_row,
    runs_only_row,
    scaling_fit,
    summary_table,
    tukey,
    varying_factors,
)
from analysis.task_outcomes import (
    TaskRuns,
    completion_outcomes,
    completions_per_run,
    read_completions,
    read_task_runs,
    with_task_outcomes,
)
from ledger.contract import (
    ANOVA_COLUMNS,
    ANOVA_FILE,
    CELL,
    GOALS_DONE,
    PAIRED_FILE,
    POLICY,
    RUN,
    RUNS_COLUMNS,
    RUNS_COMPLETION_COLUMNS,
    RUNS_FILE,
    RUNS_TASK_COLUMNS,
    SENSITIVITY_FILE,
    SUBTASKS_DONE,
    SUMMARY_FILE,
    SWEEP_FILE,
    TASKS_DONE,
)
from ledger.read import is_sweep, ledger_file, read_sweep_index


@dataclass(frozen=True)
class Report:
    """Everything `analyze` found; sweep-only fields are None for a study."""

    kind: str  # "study" or "sweep"
    path: Path
    summary: pd.DataFrame  # for a sweep: one block per cell, `cell` column first
    anova: AnovaResult | None = None
    tukey: pd.DataFrame | None = None
    crossover: Crossover | None = None
    letters: dict[str, str] = field(default_factory=dict)
    cells: pd.DataFrame | None = None  # per-cell crossover and relative regret
    fit: ScalingFit | None = None  # None when no count varies between cells
    # The counts (n_actors, n_subtasks) that vary between cells: the fit uses only these.
    scaling_factors: tuple[str, ...] = ()
    # Whether summary.csv (written by the CLI) equals the recomputed summary; None if absent.
    summary_matches_file: bool | None = None
    # A study's per-run table, curves and first run (the figures reuse them); None for a sweep.
    digest: StudyDigest | None = field(default=None, repr=False)
    # The study's unit of observation: one value per policy and event index (labelled).
    anova_event: AnovaResult | None = None
    # Per policy: lag-1 autocorrelation of its per-event mean regret (why anova_event overstates).
    autocorrelation: dict[str, float] = field(default_factory=dict)
    # paired.csv: each policy against paired_reference (analysis.paired), and why that one.
    paired: pd.DataFrame | None = None
    paired_reference: str | None = None
    paired_reference_why: str = ""
    # Task mode only: the summary's task columns (analysis.task_outcomes) are in `summary`.
    task_mode: bool = False
    # Task mode: the folder's checked tasks.csv (its means are in `summary`), or None
    # and why (absent from an older study, damaged) in `completions_note`.
    completions: pd.DataFrame | None = field(default=None, repr=False)
    completions_note: str | None = None
    # task mode: the crossover on mission time (every run has the same horizon)
    crossover_hours: Crossover | None = None
    # the per-event statistics' events (those enough runs reached); None for a sweep
    reached: ReachedCurves | None = field(default=None, repr=False)
    # the metric the report leads with, and why (``analysis.primary``); None for a sweep
    primary: Primary | None = None
    # runs.csv: one row per policy and run (``runs_table``); None for a sweep
    runs: pd.DataFrame | None = field(default=None, repr=False)
    # a sweep: per cell, the primary metric per policy, paired differences and the
    # winner (``analysis.regimes.cell_regime``; sweep.csv's result columns)
    regimes: pd.DataFrame | None = field(default=None, repr=False)
    # a sampled sweep: first-order indices of its fields (sensitivity.csv), and what
    # that file holds or why there is none
    sensitivity: pd.DataFrame | None = field(default=None, repr=False)
    sensitivity_note: str | None = None
    # a study with stop: where its rule stops (a sweep: sweep.csv's columns)
    stop: Stop | None = None
    # output.keep: runs: runs.csv is the folder's (or every cell's) recorded ledger,
    # and the per-event statistics are not computed (``RUNS_ONLY_NOTE`` says so)
    runs_only: bool = False
    # a study that ran under stop: study.json's account (runs_done, runs_asked, reason)
    stopped: dict[str, Any] | None = None

    def statistics_files(self) -> dict[str, str]:
        """File name -> text of the statistics files beside summary.csv (a sweep: its
        sweep.csv, the index of cells with each cell's results)."""
        files = {}
        if self.kind == "sweep" and self.regimes is not None and self.path.is_dir():
            index = read_sweep_index(self.path)
            table = with_results(index, self.regimes)
            files[SWEEP_FILE] = table.to_csv(index=False, lineterminator="\n")
        if self.sensitivity is not None:
            files[SENSITIVITY_FILE] = self.sensitivity.to_csv(index=False, lineterminator="\n")
        if self.runs is not None and not self.runs_only:  # else runs.csv is the ledger
            files[RUNS_FILE] = self.runs.to_csv(index=False, lineterminator="\n")
        if self.paired is not None:
            files[PAIRED_FILE] = paired_csv(self.paired)
        rows = [a for a in (self.anova, self.anova_event) if a is not None]
        if rows:
            table = pd.DataFrame(
                [{c: getattr(a, "f" if c == "f" else c) for c in ANOVA_COLUMNS} for a in rows],
                columns=list(ANOVA_COLUMNS),
            )
            files[ANOVA_FILE] = table.to_csv(index=False, lineterminator="\n")
        return files


def summary_matches(computed: pd.DataFrame, path: Path) -> bool | None:
    """Whether the summary file at ``path`` holds ``computed`` (None: there is none).

    A file that cannot be read as a summary differs.
    """
    if not path.is_file():
        return None
    try:
        written = pd.read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError):
        return False
    if list(written.columns) != list(computed.columns) or len(written) != len(computed):
        return False
    for col in computed.columns:
        a, b = computed[col], written[col]
        if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
            # The CSV round trip of a float can differ in the last bits.
            ok = np.allclose(a.to_numpy(float), b.to_numpy(float), rtol=1e-9, equal_nan=True)
        else:
            ok = (a.astype(str).to_numpy() == b.astype(str).to_numpy()).all()
        if not ok:
            return False
    return True


def analyze(
    result_dir: str | Path,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    level: float = 0.95,
    ledger: pd.DataFrame | None = None,
    digest: StudyDigest | None = None,
    min_runs: int | None = None,
    primary: str | None = None,
) -> Report:
    """Summary, ANOVA, Tukey HSD and crossover of a study; per-cell crossovers and fit of a sweep.

    A study's ledger is read a group of runs at a time (``analysis.digest``), so memory
    does not grow with the number of runs. ``ledger`` (at least ``DIGEST_COLUMNS``) or
    its ``digest``: the same when the caller already has it in memory. ``min_runs``:
    ``analysis.min_runs_per_event`` (the per-event statistics use the events that many
    runs reached; ``analysis.stats.min_runs_per_event``). ``primary``:
    ``analysis.primary`` (``analysis.primary.choose_primary`` resolves None).
    """
    path = Path(result_dir)
    if path.is_dir() and is_sweep(path):
        return _analyze_sweep(path, policy, reference, z, level, min_runs, primary)
    if digest is None:
        digest = digest_frame(ledger) if ledger is not None else read_digest(path)
    runs = digest.runs  # shared by the summary, the ANOVA, Tukey and the paired table
    summary = summary_table(None, level, runs)
    pairs = tukey(None, level, runs)
    means = dict(zip(summary[POLICY], summary["regret_per_event"], strict=True))
    folder = path if path.is_dir() else path.parent
    # task outcomes need columns the digest does not keep; task ledgers are small
    task_runs = read_task_runs(path) if _has_ledger(path) else None
    task = None if task_runs is None else task_runs.outcomes()
    completions, note, completed = None, None, None
    if task is not None:
        completions, note = read_completions(
            folder, runs[RUN].astype(int).unique(), runs[POLICY].astype(str).unique()
        )
        completed = completion_outcomes(completions, level) if completions is not None else None
    summary = with_task_outcomes(summary, task, completed)
    lead = choose_primary(primary, task is not None, completions is not None)
    runs_plus = with_tasks(runs, completions)  # tasks completed per run, where known
    summary = rank_by(summary, runs_plus, lead)
    paired_ref, why = choose_reference(runs_plus, reference, lead)
    # a folder that kept runs only has no per-event curves: those statistics are skipped
    per_event = not digest.runs_only
    reached = reached_curves(digest.curves, min_runs) if per_event else None
    rule = read_sequential(folder)
    stop = study_stop(runs_plus, lead, reference, rule) if rule is not None else None
    stopped = read_stops(folder).get("")
    return Report(
        kind="study",
        path=path,
        summary=summary,
        anova=anova(None, runs),
        tukey=pairs,
        crossover=crossover(digest.curves, policy, reference, z, min_runs) if per_event else None,
        crossover_hours=_crossover_hours(digest, policy, reference, z)
        if task is not None
        else None,
        letters=compact_letters(means, pairs) if len(pairs) else {},
        summary_matches_file=summary_matches(summary, folder / SUMMARY_FILE),
        digest=digest,
        anova_event=anova_per_event(reached.curves) if per_event else None,
        autocorrelation=lag1_autocorrelation(reached.curves) if per_event else {},
        reached=reached,
        paired=paired_table(runs_plus, paired_ref, level, first=lead.metric.paired),
        paired_reference=paired_ref,
        paired_reference_why=why,
        task_mode=task is not None,
        completions=completions,
        completions_note=note,
        runs=runs_table(runs, task_runs, completions),
        primary=lead,
        stop=stop,
        runs_only=digest.runs_only,
        stopped=stopped if isinstance(stopped, dict) else None,
    )


def runs_table(
    runs: pd.DataFrame, task: TaskRuns | None = None, completions: pd.DataFrame | None = None
) -> pd.DataFrame:
    """runs.csv: one row per policy and run (policies in the study's order, then runs).

    ``RUNS_COLUMNS`` always; in task mode ``RUNS_TASK_COLUMNS`` (from ``task``, the
    ledger's per-run outcomes) and, where the folder's tasks.csv checks,
    ``RUNS_COMPLETION_COLUMNS`` (summed over robots). ``earth_share`` is empty where
    the actors' kinds are unknown.
    """
    table = run_rows(runs)
    columns = list(RUNS_COLUMNS)
    if task is not None:
        t = task.runs.assign(**{POLICY: task.runs[POLICY].astype(str)})
        t["regret_per_hour"] = (
            t["regret_sum"] / task.mission_hours if task.mission_hours else math.nan
        )
        t["earth_share"] = t["ground"] / t["events"] if task.ground_known else math.nan
        keep = [POLICY, RUN, *RUNS_TASK_COLUMNS]
        table = table.merge(t[keep], on=[POLICY, RUN], how="left", sort=False)
        columns += RUNS_TASK_COLUMNS
        if completions is not None:
            done = completions_per_run(completions).rename(
                columns=dict(
                    zip(
                        (SUBTASKS_DONE, TASKS_DONE, GOALS_DONE),
                        RUNS_COMPLETION_COLUMNS,
                        strict=True,
                    )
                )
            )
            table = table.merge(done, on=[POLICY, RUN], how="left", sort=False)
            columns += RUNS_COMPLETION_COLUMNS
    return table[columns]


def _crossover_hours(digest: StudyDigest, policy: str, reference: str, z: float):
    """The crossover on mission time (task mode), or None without time bins."""
    if digest.bins is None or not len(digest.bins) or not math.isfinite(digest.bin_hours):
        return None
    return crossover_on_hours(digest.bins, digest.bin_hours, policy, reference, z)


def _has_ledger(path: Path) -> bool:
    try:
        ledger_file(path)
    except FileNotFoundError:
        return False
    return True


def _stopped_columns(stops: dict[str, dict[str, Any]], cell: dict) -> dict[str, Any]:
    """sweep.csv's ``runs_asked`` and ``stop_reason`` of a cell that ran under ``stop:``
    (study.json's account; ``runs`` is the runs it holds)."""
    entry = stops.get(str(cell[CELL]))
    if not isinstance(entry, dict):
        return {}
    return {"runs_asked": entry.get("runs_asked"), "stop_reason": entry.get("reason")}


def _analyze_sweep(
    path: Path,
    policy: str,
    reference: str,
    z: float,
    level: float,
    min_runs: int | None = None,
    primary: str | None = None,
) -> Report:
    # One cell's digest at a time, each read a group of runs at a time (analysis.digest)
    rows, summaries, matches, regimes = [], [], [], []
    design = read_design(path)
    rule = design.sequential if design is not None else None
    runs_only = False
    stops = read_stops(path)
    for cell, digest in cell_digests(path):
        runs_only = runs_only or digest.runs_only
        lead, runs_plus = cell_primary(path / str(cell[CELL]), digest, primary)
        regime = cell_regime(runs_plus, lead, reference, policy, level, rule)
        regimes.append({CELL: str(cell[CELL]), **regime, **_stopped_columns(stops, cell)})
        summary = summary_table(None, level, digest.runs)
        matches.append(summary_matches(summary, path / str(cell[CELL]) / SUMMARY_FILE))
        row = (
            runs_only_row(cell)
            if digest.runs_only
            else cell_crossover_row(
                None, cell, policy, reference, z, curves=digest.curves, min_runs=min_runs
            )
        )
        row.update(relative_row(summary, policy, reference))
        rows.append(row)
        summaries.append(summary.assign(cell=str(cell[CELL])))
    cells = pd.DataFrame(rows)
    summary = pd.concat(summaries, ignore_index=True) if summaries else pd.DataFrame()
    if len(summary):
        summary = summary[[CELL, *[c for c in summary.columns if c != CELL]]]
    known = [m for m in matches if m is not None]
    # sweep.csv always has the counts; fitting against counts that are the same in
    # every cell (a sweep over a model parameter) would report a meaningless fit.
    factors = varying_factors(cells) if len(cells) else []
    regime_table = pd.DataFrame(regimes)
    sensitivity, note = None, None
    if design is not None and len(regime_table):
        sensitivity, note = sensitivity_table(
            with_results(read_sweep_index(path), regime_table), design
        )
    return Report(
        kind="sweep",
        path=path,
        summary=summary,
        cells=cells,
        fit=scaling_fit(cells, factors) if factors else None,
        scaling_factors=tuple(factors),
        summary_matches_file=all(known) if known else None,
        regimes=regime_table,
        sensitivity=sensitivity,
        sensitivity_note=note,
        runs_only=runs_only,
    )
