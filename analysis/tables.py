"""Analyse a result folder (study or sweep) and print it as rich tables."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

from analysis.digest import StudyDigest, cell_digests, digest_frame, read_digest
from analysis.labels import (
    DERIVED_COLUMNS,
    META_COLUMNS,
    field_name,
    label_columns,
    value_labels,
)
from analysis.numbers import fmt
from analysis.oneway import TUKEY_P_FLOOR, anova_per_event, lag1_autocorrelation
from analysis.paired import IDENTICAL, choose_reference, paired_csv, paired_table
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
    ABSENT,
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    SCALING_FACTORS,
    AnovaResult,
    Crossover,
    ReachedCurves,
    ScalingFit,
    anova,
    cell_crossover_row,
    compact_letters,
    crossover,
    crossover_on_hours,
    format_p,
    reached_curves,
    relative_row,
    runs_only_row,
    scaling_fit,
    summary_table,
    tukey,
    varying_factors,
)
from analysis.task_outcomes import (
    HORIZON_NOTE,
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
    RUNS_ONLY_NOTE,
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


# --------------------------------------------------------------------------- rendering


#: what the summary's Tukey column means (letters from ``compact_letters``)
TUKEY_NOTE = (
    "Tukey: policies sharing a letter do not differ significantly in mean regret per "
    "event (Tukey HSD, 95%); reward/ev: the mean reward per event"
)


def ranked_paired(paired: pd.DataFrame | None, summary: pd.DataFrame) -> pd.DataFrame | None:
    """The paired table with its policies in the summary's rank order (others last), so
    that the two tables of a report read alike (paired.csv keeps the study's order)."""
    if paired is None or not len(paired) or "rank" not in summary or POLICY not in paired:
        return paired
    rank = dict(zip(summary[POLICY].astype(str), summary["rank"], strict=True))
    key = paired[POLICY].astype(str).map(rank).fillna(len(rank) + 1)
    order = np.argsort(key.to_numpy(), kind="stable")
    return paired.iloc[order].reset_index(drop=True)


def _num(value: float, digits: int = 4) -> str:
    return fmt(value, digits)


def _summary_table(
    summary: pd.DataFrame,
    letters: dict[str, str],
    title: str,
    lead: tuple[str, dict[str, float]] | None = None,
) -> Table:
    runs, events = summary["runs"], summary["events_per_run"]
    caption = (
        f"{runs.iloc[0]} runs, {_num(events.iloc[0], 6)} events per run"
        if runs.nunique() == 1 and events.nunique() == 1
        else "runs and events per run differ between policies"
    )
    caption += f"\n{TUKEY_NOTE}" if letters else "\nreward/ev: the mean reward per event"
    table = Table(title=title, caption=caption)
    table.add_column("#", justify="right", min_width=2, no_wrap=True)
    table.add_column("policy", no_wrap=True)
    if lead is not None:  # the primary metric, when it is not regret: next to the rank
        table.add_column(lead[0], justify="right", no_wrap=True, style="bold")
    if caption.startswith("runs and"):
        table.add_column("runs", justify="right")
        table.add_column("events/run", justify="right")
    for name in ("final regret", "95% CI", "regret/ev", "reward/ev"):
        table.add_column(name, justify="right", no_wrap=True)
    table.add_column("asleep", justify="right", min_width=6, no_wrap=True)
    if letters:
        table.add_column("Tukey", justify="center", min_width=5, no_wrap=True)
    for row in summary.sort_values("rank", kind="stable").itertuples(index=False):
        cells = [
            str(row.rank),
            str(row.policy),
            *([_num(lead[1].get(str(row.policy), math.nan))] if lead is not None else []),
            *(
                [str(row.runs), _num(row.events_per_run, 6)]
                if caption.startswith("runs and")
                else []
            ),
            _num(row.final_cum_regret),
            f"{_num(row.ci_low)}-{_num(row.ci_high)}",
            _num(row.regret_per_event),
            _num(row.mean_reward),
            f"{row.asleep_share:.1%}" if math.isfinite(row.asleep_share) else "-",
        ]
        if letters:
            cells.append(letters.get(str(row.policy), ""))
        table.add_row(*cells)
    return table


def lead_column(report: Report) -> tuple[str, dict[str, float]] | None:
    """(header, policy -> mean over runs) of the primary metric, when it is not regret
    (the table shows final regret already)."""
    lead, runs = report.primary, report.runs
    if lead is None or lead.name == "regret" or runs is None:
        return None
    column = {"reward": "total_reward", "tasks_completed": "tasks_completed"}[lead.name]
    if column not in runs.columns:
        return None
    header = {"reward": "reward/run", "tasks_completed": "tasks/run"}[lead.name]
    return header, runs.groupby("policy", sort=False)[column].mean().to_dict()


def _tukey_table(pairs: pd.DataFrame) -> Table:
    table = Table(title="Tukey HSD on mean regret per event")
    table.add_column("A", overflow="ellipsis")
    table.add_column("B", overflow="ellipsis")
    for name in ("A - B", "95% CI", "p", "differ?"):
        table.add_column(name, justify="right", no_wrap=True, min_width=len(name))
    for row in pairs.itertuples(index=False):
        table.add_row(
            str(row.policy_a),
            str(row.policy_b),
            _num(row.mean_diff, 3),
            f"{_num(row.ci_low, 3)}..{_num(row.ci_high, 3)}",
            format_p(row.p, TUKEY_P_FLOOR),
            "yes" if row.significant else "no",
        )
    return table


def paired_rich_table(
    paired: pd.DataFrame, title: str, caption: str | None = None, p_name: str = "Wilcoxon p"
) -> Table:
    """Per policy and metric: the mean difference, its CI, the share of runs lower, and p."""
    table = Table(title=title, caption=caption)
    table.add_column("policy", no_wrap=True)
    table.add_column("per run", no_wrap=True)
    for name in ("mean \u0394", "95% CI", "lower in", p_name):
        table.add_column(name, justify="right", no_wrap=True)
    heads = {"final_cum_regret": "final regret", "total_reward": "total reward"}
    previous = None
    for r in paired.to_dict("records"):
        name = "" if r["policy"] == previous else str(r["policy"])
        previous = r["policy"]
        metric = heads.get(r["metric"], str(r["metric"]))
        if r["note"] == IDENTICAL:
            table.add_row(name, metric, "0", "identical", "0%", "-")
            continue
        table.add_row(
            name,
            metric,
            _num(r["mean_diff"]),
            f"{_num(r['ci_low'])}..{_num(r['ci_high'])}",
            f"{r['share_lower']:.0%}" if math.isfinite(r["share_lower"]) else "-",
            format_p(r["wilcoxon_p"]),
        )
    return table


def _task_table(summary: pd.DataFrame) -> Table:
    table = Table(title="Task mode: per run (means over runs)", caption=HORIZON_NOTE)
    for name in ("policy", "events/run", "regret/ev", "regret/h"):
        table.add_column(name, justify="left" if name == "policy" else "right", no_wrap=True)
    for name in ("idle h", "wait h", "help h", "light h", "to Earth"):
        table.add_column(name, justify="right", no_wrap=True)
    for row in summary.sort_values("regret_per_event", kind="stable").itertuples(index=False):
        table.add_row(
            str(row.policy),
            _num(row.events_per_run, 5),
            _num(row.regret_per_event),
            _num(row.regret_per_hour),
            _num(row.idle_hours),
            _num(row.wait_hours),
            _num(row.help_hours),
            _num(row.delay_hours),
            f"{row.earth_share:.0%}" if math.isfinite(row.earth_share) else "-",
        )
    return table


def _completions_table(summary: pd.DataFrame) -> Table:
    table = Table(
        title="Task mode: work completed per run (summed over robots; means over runs)",
        caption="a task is complete when its last subtask has finished (help included), "
        "a goal when its last task has",
    )
    table.add_column("policy", no_wrap=True)
    for name in ("subtasks", "tasks", "95% CI", "goals", "95% CI"):
        table.add_column(name, justify="right", no_wrap=True)
    for row in summary.sort_values("tasks_per_run", ascending=False, kind="stable").itertuples(
        index=False
    ):
        table.add_row(
            str(row.policy),
            _num(row.subtasks_per_run, 5),
            _num(row.tasks_per_run, 5),
            f"{_num(row.tasks_ci_low, 5)}-{_num(row.tasks_ci_high, 5)}",
            _num(row.goals_per_run, 5),
            f"{_num(row.goals_ci_low, 5)}-{_num(row.goals_ci_high, 5)}",
        )
    return table


def anova_lines(report: Report) -> list[str]:
    """The two ANOVAs, each with its unit of observation."""
    lines = []
    if report.anova is not None:
        lines.append(
            "[bold]ANOVA[/bold], unit = run (one value per policy and run: the run's mean "
            f"regret per event; runs are independent): {report.anova.text()}"
        )
    if report.anova_event is not None:
        r1 = [v for v in report.autocorrelation.values() if math.isfinite(v)]
        lag = (
            f"lag-1 autocorrelation {min(r1):.2f} to {max(r1):.2f}"
            + (", so it overstates the evidence" if max(r1) > 0.2 else "")
            if r1
            else "consecutive events are not independent"
        )
        lines.append(
            "[bold]ANOVA[/bold], unit = event (the study's: one value per policy and event "
            f"index, the mean over runs; {lag}): {report.anova_event.text()}"
        )
    return lines


def _crossover_line(result: Crossover, scale: str = "") -> str:
    title = "[bold]Crossover[/bold]" + (f" {scale}" if scale else "")
    if result.event is None or result.unit == "hours":
        return f"{title}: {result.verdict()} - {result.reason}"
    when = f" (~{result.hours:.1f} h)" if result.hours is not None else ""
    return f"{title}: event {result.event}{when} - {result.reason}"


# Width of one swept value in the cell table: a 132-column terminal holds a few
# swept fields next to the counts and the crossover columns.
_TABLE_LABEL_WIDTH = 24
# Folder names up to this long are shown; longer ones (old slugs of lists and
# mappings) would crowd out the values, so rows are numbered in sweep.csv order.
_TABLE_CELL_WIDTH = 24


def _cells_table(cells: pd.DataFrame) -> tuple[Table, str | None]:
    """One row per cell: short labels of the swept values, varying counts, crossover, ratio.

    Raw JSON values are long (sweep.csv has them). Also returns a line naming the
    counts that are the same in every cell (None if there are none).
    """
    swept = label_columns(cells)
    fields = [c for c in swept if c not in DERIVED_COLUMNS]
    counts = [c for c in DERIVED_COLUMNS if c in cells.columns]
    # The counts the scaling fit uses are shown whenever they vary; crew and ground
    # counts only when they are needed to tell cells apart.
    shown_counts = [
        c for c in counts if c in swept or (c in SCALING_FACTORS and c in varying_factors(cells))
    ]
    constant = [c for c in counts if cells[c].nunique() <= 1]
    results = [c for c in ("crossover", "ratio") if c in cells.columns]
    # A swept field with one value in the grid tells no cells apart: it joins the note.
    same = [
        c
        for c in cells.columns
        if c not in META_COLUMNS and c not in DERIVED_COLUMNS and c not in swept
    ]
    note = None
    if (constant or same) and len(cells):
        parts = [f"{field_name(c)}={value_labels(cells[c].tolist())[0]}" for c in same]
        parts += [f"{c}={cells[c].iloc[0]}" for c in constant]
        note = ", ".join(parts) + " in every cell"
        if not varying_factors(cells):
            note += ": no scaling fit"
    names = [str(c) for c in cells[CELL]]
    show_names = _show_names(cells)
    table = Table(title="Crossover per sweep cell" if "crossover" in cells else "Sweep cells")
    if show_names:
        table.add_column(CELL, no_wrap=True, overflow="ellipsis")
    else:
        table.add_column("#", justify="right", no_wrap=True)
    labels = {c: value_labels(cells[c].tolist(), _TABLE_LABEL_WIDTH) for c in fields}
    for c in fields:
        table.add_column(field_name(c), no_wrap=True, overflow="ellipsis")
    for c in [*shown_counts, *results]:
        table.add_column(c, justify="right", no_wrap=True)
    for i, row in enumerate(cells.to_dict("records")):
        values = [names[i] if show_names else str(i)]
        values += [labels[c][i] for c in fields]
        for name in [*shown_counts, *results]:
            value = row[name]
            if name == "crossover" and not np.isfinite(value):
                values.append(
                    "absent" if str(row.get("reason", "")).startswith(ABSENT) else "never"
                )
            elif name == "crossover":
                values.append(str(int(value)))
            elif isinstance(value, float):
                values.append(_num(value))
            else:
                values.append(str(value))
        table.add_row(*values)
    return table, note


def _show_names(cells: pd.DataFrame) -> bool:
    """Whether the cell table shows folder names (else row numbers, in sweep.csv order)."""
    fields = [c for c in label_columns(cells) if c not in DERIVED_COLUMNS]
    # Without a varying swept field the folder name is the only label, shown in full.
    return not fields or max((len(str(c)) for c in cells[CELL]), default=0) <= _TABLE_CELL_WIDTH


def _fit_line(report: Report) -> str | None:
    """The scaling fit, saying which counts it uses; None for a study."""
    if report.kind != "sweep" or report.cells is None or not len(report.cells):
        return None
    if report.fit is None:
        return None  # the line under the cell table says the counts are constant
    fixed = [f for f in SCALING_FACTORS if f not in report.scaling_factors]
    scope = ""
    if fixed:
        same = ", ".join(f"{f}={report.cells[f].iloc[0]}" for f in fixed if f in report.cells)
        scope = f" on {', '.join(report.scaling_factors)} only ({same} in every cell)"
    return f"[bold]Scaling fit[/bold]{scope}: {report.fit.text()}"


def stop_line(report: Report, bold: bool = True) -> str | None:
    """What ``stop:`` did (the terminal summary and report.html say it): the runs done
    of those asked and why it stopped; a sweep, over its cells. A folder an earlier
    version wrote with ``analysis.sequential`` ran every run: where the rule would have
    stopped it. None without a rule."""
    head = "[bold]Stopping rule[/bold]" if bold else "Stopping rule"
    if report.kind == "study":
        if report.stopped is not None:
            done, asked = report.stopped.get("runs_done"), report.stopped.get("runs_asked")
            return (
                f"{head} (stop:, runs in run order, differences from "
                f"{report.paired_reference}): {done} of {asked} runs done: "
                f"{report.stopped.get('reason')}"
            )
        if report.stop is None:
            return None
        total = len(report.runs[RUN].unique()) if report.runs is not None else report.stop.runs
        return (
            f"{head} (analysis.sequential, runs in run order, differences from "
            f"{report.paired_reference}; every run was done): {report.stop.reason()}"
            + (f" of {total}" if report.stop.reached else "")
        )
    r = report.regimes
    if r is None or not len(r) or "runs_needed" not in r:
        return None
    ran = int(r["runs"].sum())
    if "runs_asked" in r and r["runs_asked"].notna().all():
        asked = int(r["runs_asked"].sum())
        return (
            f"{head} (stop:, each cell in run order): {int(r['stop_reached'].sum())} of "
            f"{len(r)} cells stopped at the half-width; {ran} of the {asked} runs asked "
            f"were done ({1 - ran / asked:.0%} fewer; sweep.csv's stop_reason)"
            if asked
            else f"{head}: no runs"
        )
    needed = int(r["runs_needed"].sum())
    return (
        f"{head} (analysis.sequential, runs in run order; every run was done): "
        f"{int(r['stop_reached'].sum())} of {len(r)} cells reached the half-width; "
        f"{needed} of the {ran} runs were needed ({1 - needed / ran:.0%} fewer)"
        if ran
        else f"{head}: no runs"
    )


def render(report: Report, console: Console | None = None) -> None:
    """Print the report: ranked policies, ANOVA, Tukey pairs, crossover (or sweep cells)."""
    console = console or Console()
    console.print(f"[bold]{report.kind.capitalize()}[/bold] {report.path}")
    if report.summary_matches_file is False:
        console.print(
            f"[yellow]{SUMMARY_FILE} differs from the summary recomputed from the ledger[/yellow]"
        )
    if report.kind == "study":
        lead = report.primary
        words = "regret" if lead is None else lead.metric.words
        console.print(
            _summary_table(
                report.summary, report.letters, f"Policies ranked by {words}", lead_column(report)
            )
        )
        if lead is not None:
            console.print(
                f"Primary metric: {lead.metric.words} (analysis.primary: {lead.name}): {lead.why}",
                markup=False,
                highlight=False,
            )
        if report.task_mode:
            console.print(_task_table(report.summary))
            if report.completions_note is not None:
                console.print(report.completions_note, style="yellow", markup=False)
            else:
                console.print(_completions_table(report.summary))
        if report.paired is not None and len(report.paired):
            console.print(
                paired_rich_table(
                    ranked_paired(report.paired, report.summary),
                    f"Paired per-run differences from {report.paired_reference} "
                    f"({report.paired_reference_why})",
                    "policy - reference per run (common random numbers); lower in = share of "
                    "runs where the policy's value is below the reference's",
                )
            )
        for line in anova_lines(report):
            console.print(line)
        if report.runs_only:
            console.print(RUNS_ONLY_NOTE, style="yellow", markup=False, highlight=False)
        if report.tukey is not None and len(report.tukey):
            console.print(_tukey_table(report.tukey))
        if report.crossover is not None:
            on = "" if lead is None or lead.name == "regret" else "on cumulative regret"
            console.print(_crossover_line(report.crossover, on))
        if report.crossover_hours is not None:
            console.print(_crossover_line(report.crossover_hours, "on mission time"))
        line = stop_line(report)
        if line is not None:
            console.print(line)
        return
    if report.cells is not None:
        cells = report.cells
        if report.runs_only:
            # no cell has a crossover: one line says why, not a line per cell
            cells = cells.drop(columns=["crossover", "reason"], errors="ignore")
        table, note = _cells_table(cells)
        console.print(table)
        if note:
            console.print(f"  {note}")
        if report.runs_only:
            console.print(RUNS_ONLY_NOTE, style="yellow", markup=False, highlight=False)
        numbered = not _show_names(report.cells)
        for i, row in enumerate(report.cells.itertuples(index=False)):
            if report.runs_only:
                break
            if not np.isfinite(row.crossover):
                where = f"#{i} {row.cell}" if numbered else str(row.cell)
                verdict = "not computed" if str(row.reason).startswith(ABSENT) else "never crossed"
                console.print(f"  {where}: {verdict} - {row.reason}")
    line = _fit_line(report)
    if line is not None:
        console.print(line)
    if report.regimes is not None and len(report.regimes):
        wins = report.regimes["winner"].astype(str).value_counts()
        console.print(
            "[bold]Regimes[/bold] (sweep.csv, figures/regimes): winner by "
            f"{report.regimes['primary'].iloc[0]} in "
            + ", ".join(f"{n} cell(s) {w}" for w, n in wins.items())
            + " (tie: the paired 95% CI of the best against the second best holds 0)"
        )
    line = stop_line(report)
    if line is not None:
        console.print(line)
    if report.sensitivity_note is not None:
        console.print(report.sensitivity_note, markup=False, highlight=False)
