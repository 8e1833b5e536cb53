"""``report.html``: one self-contained page per result folder (a sweep: an index page and
one page per cell), readable offline on a laptop or a phone.

Nothing is fetched: the figures are the SVG files ``write_figures`` wrote, inlined; the
style sheet is in the page; there is no script. Every text that comes from the
scenario or the ledger (the YAML, labels, names) is HTML-escaped.
"""

from __future__ import annotations

import html
import math
import os
import re
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from analysis.tables import anova_lines
from ledger.contract import CELL, PAIRED_FILE, POLICY, REPORT_FILE, RESOLVED_SCENARIO_FILE
from ledger.links import refuse_link_write

if TYPE_CHECKING:
    from analysis.tables import Report

#: figures in reading order, with a caption; others found in the folder follow
FIGURE_CAPTIONS = {
    "cumulative_regret": "Mean cumulative regret per policy (symlog axis, bands: 95% CI).",
    "crossover": "The crossover pair with the crossover test's own \u00b1z SE bands "
    "(the criterion, not a confidence interval).",
    "regret_per_event": "Mean regret per event over runs (95% CI), ANOVA and Tukey letters.",
    "outcomes_over_time": "Reward, cost and share of requests sent to a sleeping or "
    "off-duty actor over mission time (95% CI over runs).",
    "actor_share": "Each actor's share of a policy's requests over mission time.",
    "task_outcomes": "Task mode: robot idle hours, requests, wait, help, light-time delay, "
    "share of requests sent to Earth, and tasks and goals completed per run (95% CI). "
    "Policies see different numbers of events, so compare regret per event, not final regret.",
    "drift_regret": "Regret per request over time with each change marked, and the rate in "
    "the 24 h before and after each change (95% CI).",
    "single_run": "One run's cumulative regret, choices of an asleep actor marked.",
    "actor_trace": "One actor's state over run 0.",
    "paired": "Per-run differences against the reference policy.",
    "relative_regret": "Final regret ratio per cell (log axis, 95% CI over paired runs).",
    "sweep_regret_curves": "Mean cumulative regret of every cell.",
    "sweep_quantity": "Swept quantity against the final ratio and the crossover.",
    "crossover_scaling": "Crossover event against the counts that vary, with the linear fit.",
    "regimes": "Regime map: the winner of each cell by the primary metric (grey: a tie, the "
    "paired 95% CI of the best against the second best holds 0) and the paired difference "
    "of the compared policy from the reference (sweep.csv).",
}

_CSS = """
:root { color-scheme: light; --ink: #1b1b1b; --muted: #5a5a5a; --rule: #d9d9d9; }
* { box-sizing: border-box; }
body { margin: 0; font: 16px/1.5 system-ui, -apple-system, "Segoe UI", sans-serif;
  color: var(--ink); background: #fff; }
main { max-width: 1440px; margin: 0 auto; padding: 1rem 2rem; }
h1 { font-size: 1.6rem; margin: 0.5rem 0; } h2 { font-size: 1.25rem; margin-top: 2rem;
  border-bottom: 1px solid var(--rule); }
p.meta { color: var(--muted); }
.scroll { overflow-x: auto; -webkit-overflow-scrolling: touch; }
table { border-collapse: collapse; font-size: 0.9rem; margin: 0.5rem 0; }
th, td { padding: 0.25rem 0.6rem; border-bottom: 1px solid var(--rule); text-align: right;
  white-space: nowrap; }
th:first-child, td:first-child { text-align: left; }
figure { margin: 1.5rem 0; }
figure svg { display: block; width: 100%; height: auto; max-width: 100%; }
figcaption { color: var(--muted); font-size: 0.9rem; }
pre { background: #f6f6f6; padding: 0.75rem; overflow-x: auto; font-size: 0.8rem; }
nav a { margin-right: 1rem; }
@media (max-width: 600px) { body { font-size: 15px; } main { padding: 0.5rem; }
  th, td { padding: 0.2rem 0.35rem; }
  /* a figure scaled to 390 px has unreadable text: it keeps 640 px and scrolls in its
     own box, as wide tables do; the page itself never scrolls sideways */
  figure { overflow-x: auto; -webkit-overflow-scrolling: touch; }
  figure svg { width: 640px; max-width: none; } }
"""


def esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _number(value: object) -> str:
    if isinstance(value, float):
        if math.isnan(value):
            return ""
        return f"{value:.4g}"
    return str(value)


def table_html(frame: pd.DataFrame | None, caption: str | None = None) -> str:
    """A DataFrame as an escaped HTML table (floats to 4 significant digits)."""
    if frame is None or not len(frame):
        return "<p>none</p>"
    head = "".join(f"<th>{esc(c)}</th>" for c in frame.columns)
    rows = []
    for record in frame.itertuples(index=False):
        cells = "".join(f"<td>{esc(_number(v))}</td>" for v in record)
        rows.append(f"<tr>{cells}</tr>")
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    return (
        f'<div class="scroll"><table>{cap}<thead><tr>{head}</tr></thead>'
        f"<tbody>{''.join(rows)}</tbody></table></div>"
    )


_PROLOGUE = re.compile(r"\A(\s*<\?xml[^>]*\?>)?\s*(<!DOCTYPE[^>]*>)?\s*", re.S)


def inline_svg(path: Path) -> str:
    """An SVG file's ``<svg>`` element, for inlining (its XML prologue removed)."""
    text = path.read_text(encoding="utf-8")
    return _PROLOGUE.sub("", text, count=1)


def figure_files(folder: Path) -> list[Path]:
    """The SVG figures of ``folder`` in reading order (``FIGURE_CAPTIONS`` first)."""
    if not folder.is_dir():
        return []
    found = {p.stem: p for p in folder.glob("*.svg")}
    order = [found.pop(name) for name in FIGURE_CAPTIONS if name in found]
    return order + [found[k] for k in sorted(found)]


def figures_html(paths: Iterable[Path]) -> str:
    parts = []
    for path in paths:
        caption = FIGURE_CAPTIONS.get(path.stem, path.stem.replace("_", " "))
        parts.append(
            f'<figure id="fig-{esc(path.stem)}">{inline_svg(path)}'
            f"<figcaption>{esc(caption)} ({esc(path.name)})</figcaption></figure>"
        )
    return "\n".join(parts)


def page(title: str, body: str) -> str:
    return (
        '<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{esc(title)}</title><style>{_CSS}</style></head>"
        f"<body><main>{body}</main></body></html>\n"
    )


def write_atomic(path: Path, text: str) -> Path:
    """``text`` into ``path`` through a temporary file and a rename: never half written."""
    refuse_link_write(path)  # nothing written through a link inside a result folder
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        # mkstemp makes the file 0600; a report is for reading like the figures
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def _scenario_html(folder: Path) -> tuple[str, str]:
    """(name, escaped <pre> of the resolved YAML) of a folder."""
    resolved = folder / RESOLVED_SCENARIO_FILE
    try:
        text = resolved.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return folder.name, "<p>no scenario.resolved.yaml in this folder</p>"
    name = folder.name
    match = re.search(r"^name:\s*(.+)$", text, re.M)
    if match:
        name = match.group(1).strip().strip("'\"")
    return (
        name,
        f"<details><summary>{esc(RESOLVED_SCENARIO_FILE)}</summary><pre>{esc(text)}</pre></details>",
    )


def read_paired(folder: Path) -> pd.DataFrame | None:
    path = folder / PAIRED_FILE
    if not path.is_file():
        return None
    try:
        return pd.read_csv(path)
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _statistics_html(report: Report) -> str:
    parts = []
    lines = anova_lines(report)  # both units, each labelled, as printed
    if lines:
        parts.append(
            "<h2>ANOVA</h2>"
            + "".join(f"<p>{esc(line.replace('[bold]ANOVA[/bold], ', ''))}</p>" for line in lines)
        )
    if report.tukey is not None:
        parts.append("<h2>Tukey HSD</h2>" + table_html(report.tukey))
    cross = report.crossover
    if cross is not None:
        when = f"event {cross.event}" if cross.event is not None else cross.verdict()
        hours = f" (~{cross.hours:.1f} h)" if cross.hours is not None else ""
        parts.append(
            f"<h2>Crossover</h2><p>{esc(cross.policy)} vs {esc(cross.reference)}, "
            f"\u00b1{cross.z:g} SE: {esc(when + hours)}: {esc(cross.reason)}</p>"
        )
    return "\n".join(parts)


def study_page(
    folder: Path, report: Report, paired: pd.DataFrame | None = None, extra: Sequence[str] = ()
) -> str:
    """The HTML text of a study folder's report."""
    name, scenario = _scenario_html(folder)
    summary = report.summary
    paired = paired if paired is not None else read_paired(folder)
    runs = int(summary["runs"].max()) if "runs" in summary and len(summary) else 0
    lead = getattr(report, "primary", None)
    ranked = summary.sort_values("rank", kind="stable") if "rank" in summary else summary
    body = [
        f"<h1>{esc(name)}</h1>",
        f'<p class="meta">{esc(folder)}: {runs} runs per policy</p>',
        "<h2>Scenario</h2>",
        scenario,
        "<h2>Summary</h2>",
    ]
    if lead is not None:
        body.append(
            f"<p>Ranked by {esc(lead.metric.words)} (analysis.primary: {esc(lead.name)}): "
            f"{esc(lead.why)}.</p>"
        )
    body.append(table_html(ranked))
    if paired is not None:
        body += ["<h2>Paired comparison</h2>", table_html(paired)]
    body.append(_statistics_html(report))
    body += list(extra)
    body += ["<h2>Figures</h2>", figures_html(figure_files(folder / "figures"))]
    return page(f"{name}: mission-sim report", "\n".join(body))


def outcome_tables(report: Report, scenario: dict | None) -> list[str]:
    """Task-mode means and drift rates from the report's digest, as HTML sections."""
    from analysis.figures.inputs import change_rates, drift_changes, earth_actors, task_table

    digest = report.digest
    out: list[str] = []
    if digest is None:
        return out
    if digest.tasks is not None and len(digest.tasks):
        table = task_table(digest.tasks, digest.actor_runs, earth_actors(scenario))
        means = table.drop(columns=["run"]).groupby(POLICY, observed=True, sort=False).mean()
        out += [
            "<h2>Task mode</h2><p>Means over runs: requests and robot idle hours per run, "
            "wait, help and light-time delay per request, share of requests sent to Earth. "
            "Event counts differ between policies, so final regret compares different "
            "horizons: use regret per event.</p>",
            table_html(means.reset_index()),
        ]
    if report.task_mode:
        out.append(completions_html(report))
    changes = drift_changes(scenario)
    if changes and digest.bins is not None:
        rates = change_rates(digest.bins, digest.bin_hours, changes)
        out += [
            "<h2>Regret around each change</h2><p>Mean regret per request in the 24 h "
            "before and after each change, 95% CI over runs.</p>",
            table_html(rates),
        ]
    return out


def completions_html(report: Report) -> str:
    """Task mode: tasks and goals completed per run per policy, or why they are not shown."""
    from analysis.task_outcomes import COMPLETION_SUMMARY_COLUMNS

    head = "<h2>Work completed</h2>"
    if report.completions_note is not None:
        return f"{head}<p>{esc(report.completions_note)}</p>"
    return (
        f"{head}<p>Subtasks, tasks and goals completed per run (summed over robots), means "
        "over runs with 95% CI: a task is complete when its last subtask has finished "
        "(help included), a goal when its last task has.</p>"
        + table_html(report.summary[[POLICY, *COMPLETION_SUMMARY_COLUMNS]])
    )


def write_study_report(
    folder: str | Path,
    report: Report,
    paired: pd.DataFrame | None = None,
    scenario: dict | None = None,
) -> Path:
    """Write ``folder/report.html`` for a study (atomically) and return its path."""
    folder = Path(folder)
    extra = outcome_tables(report, scenario)
    return write_atomic(folder / REPORT_FILE, study_page(folder, report, paired, extra))


def write_sweep_report(folder: str | Path, report: Report) -> list[Path]:
    """A sweep's index page (its cells table, sweep figures, links) and one page per cell."""
    folder = Path(folder)
    written = []
    cells = report.cells if report.cells is not None else pd.DataFrame({CELL: []})
    links = []
    for cell in cells[CELL].astype(str) if CELL in cells else []:
        sub = folder / cell
        if not sub.is_dir():
            continue
        block = report.summary[report.summary[CELL].astype(str) == cell].drop(columns=[CELL])
        name, scenario = _scenario_html(sub)
        body = [
            f'<nav><a href="../{REPORT_FILE}">\u2190 sweep index</a></nav>',
            f"<h1>{esc(name)}: cell {esc(cell)}</h1>",
            "<h2>Scenario</h2>",
            scenario,
            "<h2>Summary</h2>",
            table_html(block),
            "<h2>Figures</h2>",
            figures_html(figure_files(sub / "figures")),
        ]
        written.append(
            write_atomic(sub / REPORT_FILE, page(f"{cell}: mission-sim", "\n".join(body)))
        )
        links.append(f'<li><a href="{esc(cell)}/{REPORT_FILE}">{esc(cell)}</a></li>')
    name, scenario = _scenario_html(folder)
    body = [
        f"<h1>{esc(name)} (sweep)</h1>",
        f'<p class="meta">{esc(folder)}: {len(links)} cells</p>',
        "<h2>Cells</h2>",
        f"<ul>{''.join(links)}</ul>",
        table_html(cells),
    ]
    if report.fit is not None:
        body.append(f"<p>Scaling fit: {esc(report.fit.text())}</p>")
    if report.regimes is not None and len(report.regimes):
        shown = ["cell", "primary", "winner", "best", "runner_up", "compared", "reference"]
        shown += ["difference", "difference_ci_low", "difference_ci_high"]
        body += [
            "<h2>Regimes</h2>",
            "<p>Per cell: the winner by the primary metric (tie: the paired 95% CI of the "
            "best against the second best holds 0) and the paired difference of the compared "
            "policy from the reference; every policy's value is in sweep.csv.</p>",
            table_html(report.regimes[[c for c in shown if c in report.regimes]]),
        ]
    body += [
        "<h2>Scenario</h2>",
        scenario,
        "<h2>Figures</h2>",
        figures_html(figure_files(folder / "figures")),
    ]
    written.append(write_atomic(folder / REPORT_FILE, page(f"{name}: sweep", "\n".join(body))))
    return written


def write_report(
    folder: str | Path, report: Report, paired: pd.DataFrame | None = None
) -> list[Path]:
    """``report.html`` of a study or sweep folder (``paired``: a paired-statistics table;
    default: ``paired.csv`` of the folder if there is one)."""
    from analysis.figures.inputs import read_scenario

    folder = Path(folder)
    if report.kind == "sweep":
        return write_sweep_report(folder, report)
    return [write_study_report(folder, report, paired, read_scenario(folder))]
