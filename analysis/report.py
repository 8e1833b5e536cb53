"""Analyse a result folder (study or sweep) and print it as rich tables."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

from analysis.load import STATS_COLUMNS, is_sweep, iter_cells, load, read_sweep_index
from analysis.stats import (
    DEFAULT_POLICY,
    DEFAULT_REFERENCE,
    DEFAULT_Z,
    AnovaResult,
    Crossover,
    ScalingFit,
    anova,
    cell_crossover_row,
    compact_letters,
    crossover,
    format_p,
    regret_curves,
    relative_row,
    scaling_fit,
    summary_table,
    tukey,
)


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
    fit: ScalingFit | None = None
    # Whether summary.csv (written by the CLI) equals the recomputed summary; None if absent.
    summary_matches_file: bool | None = None


def _matches(computed: pd.DataFrame, path: Path) -> bool | None:
    if not path.is_file():
        return None
    written = pd.read_csv(path)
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
) -> Report:
    """Summary, ANOVA, Tukey HSD and crossover of a study; per-cell crossovers and fit of a sweep."""
    path = Path(result_dir)
    if path.is_dir() and is_sweep(path):
        return _analyze_sweep(path, policy, reference, z, level)
    ledger = load(path, columns=(*STATS_COLUMNS, "hours"))
    summary = summary_table(ledger, level)
    pairs = tukey(ledger, level)
    means = dict(zip(summary["policy"], summary["regret_per_event"], strict=True))
    folder = path if path.is_dir() else path.parent
    return Report(
        kind="study",
        path=path,
        summary=summary,
        anova=anova(ledger),
        tukey=pairs,
        crossover=crossover(regret_curves(ledger), policy, reference, z),
        letters=compact_letters(means, pairs) if len(pairs) else {},
        summary_matches_file=_matches(summary, folder / "summary.csv"),
    )


def _analyze_sweep(path: Path, policy: str, reference: str, z: float, level: float) -> Report:
    # One cell in memory at a time: a sweep of 500-run cells would not fit at once.
    rows, summaries, matches = [], [], []
    for cell, ledger in iter_cells(path, STATS_COLUMNS):
        summary = summary_table(ledger, level)
        matches.append(_matches(summary, path / str(cell["cell"]) / "summary.csv"))
        row = cell_crossover_row(ledger, cell, policy, reference, z)
        row.update(relative_row(summary, policy, reference))
        rows.append(row)
        summaries.append(summary.assign(cell=str(cell["cell"])))
    cells = pd.DataFrame(rows)
    summary = pd.concat(summaries, ignore_index=True) if summaries else pd.DataFrame()
    if len(summary):
        summary = summary[["cell", *[c for c in summary.columns if c != "cell"]]]
    known = [m for m in matches if m is not None]
    return Report(
        kind="sweep",
        path=path,
        summary=summary,
        cells=cells,
        fit=scaling_fit(cells) if len(cells) else None,
        summary_matches_file=all(known) if known else None,
    )


# --------------------------------------------------------------------------- rendering


def _num(value: float, digits: int = 4) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return f"{value:.{digits}g}"


def _summary_table(summary: pd.DataFrame, letters: dict[str, str], title: str) -> Table:
    runs, events = summary["runs"], summary["events_per_run"]
    caption = (
        f"{runs.iloc[0]} runs, {_num(events.iloc[0], 6)} events per run"
        if runs.nunique() == 1 and events.nunique() == 1
        else "runs and events per run differ between policies"
    )
    table = Table(title=title, caption=caption)
    table.add_column("#", justify="right", min_width=2, no_wrap=True)
    table.add_column("policy", no_wrap=True)
    if caption.startswith("runs and"):
        table.add_column("runs", justify="right")
        table.add_column("events/run", justify="right")
    for name in ("final regret", "95% CI", "regret/ev", "reward"):
        table.add_column(name, justify="right", no_wrap=True)
    table.add_column("asleep", justify="right", min_width=6, no_wrap=True)
    if letters:
        table.add_column("Tukey", justify="center", min_width=5, no_wrap=True)
    for row in summary.sort_values("rank", kind="stable").itertuples(index=False):
        cells = [
            str(row.rank),
            str(row.policy),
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
            format_p(row.p),
            "yes" if row.significant else "no",
        )
    return table


def _crossover_line(result: Crossover) -> str:
    if result.event is None:
        return f"[bold]Crossover[/bold]: never crossed - {result.reason}"
    when = f" (~{result.hours:.1f} h)" if result.hours is not None else ""
    return f"[bold]Crossover[/bold]: event {result.event}{when} - {result.reason}"


def _cells_table(cells: pd.DataFrame) -> Table:
    table = Table(title="Crossover per sweep cell")
    shown = [c for c in cells.columns if c not in ("reason", "policy_final", "reference_final")]
    for name in shown:
        table.add_column(name, justify="left" if name == "cell" else "right")
    for row in cells[shown].itertuples(index=False):
        values = []
        for name, value in zip(shown, row, strict=True):
            if name == "crossover":
                values.append("never" if not np.isfinite(value) else str(int(value)))
            elif isinstance(value, float):
                values.append(_num(value))
            else:
                values.append(str(value))
        table.add_row(*values)
    return table


def render(report: Report, console: Console | None = None) -> None:
    """Print the report: ranked policies, ANOVA, Tukey pairs, crossover (or sweep cells)."""
    console = console or Console()
    console.print(f"[bold]{report.kind.capitalize()}[/bold] {report.path}")
    if report.summary_matches_file is False:
        console.print(
            "[yellow]summary.csv differs from the summary recomputed from the ledger[/yellow]"
        )
    if report.kind == "study":
        console.print(_summary_table(report.summary, report.letters, "Policies ranked by regret"))
        if report.anova is not None:
            console.print(
                f"[bold]ANOVA[/bold] (mean regret per event per run): {report.anova.text()}"
            )
        if report.tukey is not None and len(report.tukey):
            console.print(_tukey_table(report.tukey))
        if report.crossover is not None:
            console.print(_crossover_line(report.crossover))
        return
    if report.cells is not None:
        console.print(_cells_table(report.cells))
        for row in report.cells.itertuples(index=False):
            if not np.isfinite(row.crossover):
                console.print(f"  {row.cell}: never crossed - {row.reason}")
    if report.fit is not None:
        console.print(f"[bold]Scaling fit[/bold]: {report.fit.text()}")


def sweep_cells(path: str | Path) -> pd.DataFrame:
    """The sweep.csv table (re-exported for callers that only need the grid)."""
    return read_sweep_index(path)
