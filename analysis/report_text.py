"""The printed report of a result folder: its rich tables and lines in the terminal,
and the lines ``report.html`` shares with it (the ANOVA, the stopping rule, the Tukey
note)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

from analysis.labels import (
    DERIVED_COLUMNS,
    META_COLUMNS,
    field_name,
    label_columns,
    value_labels,
)
from analysis.numbers import fmt
from analysis.oneway import TUKEY_P_FLOOR
from analysis.paired import IDENTICAL
from analysis.stats import (
    ABSENT,
    SCALING_FACTORS,
    Crossover,
    format_p,
    varying_factors,
)
from analysis.tables import Report
from analysis.task_outcomes import (
    HORIZON_NOTE,
)
from ledger.contract import (
    CELL,
    POLICY,
    RUN,
    RUNS_ONLY_NOTE,
    SUMMARY_FILE,
)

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
    if report.fit is None or report.runs_only:
        # constant counts: the line under the cell table says so; runs kept only: the
        # crossover it fits was never computed (RUNS_ONLY_NOTE says so)
        return None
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
