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

from analysis.numbers import fmt
from analysis.report_text import TUKEY_NOTE, anova_lines, lead_column, ranked_paired
from ledger.contract import (
    CELL,
    PAIRED_FILE,
    POLICY,
    REPORT_FILE,
    RESOLVED_SCENARIO_FILE,
    RUNS_ONLY_NOTE,
)
from ledger.links import refuse_link_write

if TYPE_CHECKING:
    from analysis.tables import Report

#: figures in reading order, with a caption; others found in the folder follow
FIGURE_CAPTIONS = {
    "cumulative_regret": "Mean cumulative regret per policy (symlog axis, bands: 95% CI).",
    "crossover": "The crossover pair with the crossover test's own \u00b1z SE bands "
    "(the criterion, not a confidence interval).",
    "regret_per_event": "Mean regret per event over runs: a dot per policy at its mean with "
    "its 95% CI on a linear axis (lowest regret on top), ANOVA and Tukey letters.",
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
    "paired": "Per-run differences against the reference policy: a dot per run, the black "
    "diamond the mean of the runs with its 95% CI (symlog axis).",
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
th:first-child, td:first-child, .name { text-align: left; }
figure { margin: 1.5rem 0; }
figure svg { display: block; width: 100%; height: auto; max-width: 100%; }
figcaption { color: var(--muted); font-size: 0.9rem; }
pre { background: #f6f6f6; padding: 0.75rem; overflow-x: auto; font-size: 0.8rem; }
nav a { margin-right: 1rem; }
figcaption a { color: inherit; }
svg.timeline { display: block; width: 100%; height: auto; }
.timeline-box { overflow-x: auto; -webkit-overflow-scrolling: touch; }
details { margin: 0.5rem 0; } details > summary { cursor: pointer; font-weight: 600; }
p.legend { font-size: 0.85rem; } .key { white-space: nowrap; margin-right: 0.6rem; }
.swatch { display: inline-block; width: 0.8em; height: 0.8em; margin-right: 0.25em;
  vertical-align: -0.05em; border: 1px solid #0003; }
@media (max-width: 600px) { body { font-size: 15px; } main { padding: 0.5rem; }
  th, td { padding: 0.2rem 0.35rem; }
  /* a figure fits the phone's width (its PNG, linked below it, is there to zoom into);
     the key tables become one card per row, each number beside its name, so that
     nothing needs scrolling sideways */
  table.cards, table.cards tbody { display: block; width: 100%; }
  table.cards thead { display: none; }
  table.cards tr { display: grid; grid-template-columns: 1fr 1fr; grid-auto-flow: dense;
    column-gap: 1rem; border: 1px solid var(--rule); border-radius: 4px;
    margin: 0 0 0.5rem; padding: 0.2rem 0.5rem; }
  table.cards td { display: flex; justify-content: space-between; gap: 0.5rem;
    border: none; white-space: normal; text-align: right; padding: 0.05rem 0; }
  table.cards td::before { content: attr(data-label); color: var(--muted);
    text-align: left; }
  table.cards td[data-label="policy"] { grid-column: 1 / -1; font-weight: 600; }
  table.cards caption { text-align: left; }
  /* a timeline's lanes need room: it scrolls in its own box, and says so */
  svg.timeline { min-width: 760px; } .timeline-box::before { content: "scroll sideways →";
    color: var(--muted); font-size: 0.8rem; } }
"""


def esc(value: object) -> str:
    return html.escape(str(value), quote=True)


def _number(value: object) -> str:
    if isinstance(value, float) and math.isnan(value):
        return ""
    return fmt(value)


#: the summary's and paired table's columns as the page names them
HEADINGS = {
    "rank": "#",
    "events_per_run": "events/run",
    "final_cum_regret": "final regret",
    "ci_low": "95% CI low",
    "ci_high": "95% CI high",
    "regret_per_event": "regret/event",
    "mean_reward": "reward/event",
    "asleep_share": "asleep share",
    "mean_diff": "mean \u0394",
    "share_lower": "share lower",
    "wilcoxon_p": "Wilcoxon p",
    "tasks_per_run": "tasks/run",
    "tasks_ci_low": "tasks 95% CI low",
    "tasks_ci_high": "tasks 95% CI high",
    "regret_per_hour": "regret/hour",
    "idle_hours": "idle hours",
    "wait_hours": "wait hours",
    "help_hours": "help hours",
    "delay_hours": "delay hours",
    "earth_share": "Earth share",
    "subtasks_per_run": "subtasks/run",
    "goals_per_run": "goals/run",
    "goals_ci_low": "goals 95% CI low",
    "goals_ci_high": "goals 95% CI high",
}


def table_html(frame: pd.DataFrame | None, caption: str | None = None, cards: bool = False) -> str:
    """A DataFrame as an escaped HTML table (numbers as ``analysis.numbers.fmt`` writes
    them). ``cards``: at phone width, one card per row, each cell labelled with its
    column (``HEADINGS`` names the known ones)."""
    if frame is None or not len(frame):
        return "<p>none</p>"
    names = [HEADINGS.get(str(c), str(c)) if cards else str(c) for c in frame.columns]
    # the policy's name reads left-aligned wherever its column stands
    named = [' class="name"' if str(c) == POLICY else "" for c in frame.columns]
    head = "".join(f"<th{k}>{esc(c)}</th>" for c, k in zip(names, named, strict=True))
    rows = []
    for record in frame.itertuples(index=False):
        cells = "".join(
            f'<td{k} data-label="{esc(n)}">{esc(_number(v))}</td>'
            if cards
            else f"<td{k}>{esc(_number(v))}</td>"
            for n, k, v in zip(names, named, record, strict=True)
        )
        rows.append(f"<tr>{cells}</tr>")
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    kind = ' class="cards"' if cards else ""
    return (
        f'<div class="scroll"><table{kind}>{cap}<thead><tr>{head}</tr></thead>'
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
        png = path.with_suffix(".png")
        # relative to the page: figures/ beside report.html
        link = f' <a href="figures/{esc(png.name)}">full-size PNG</a>' if png.is_file() else ""
        parts.append(
            f'<figure id="fig-{esc(path.stem)}">{inline_svg(path)}'
            f"<figcaption>{esc(caption)} ({esc(path.name)}){link}</figcaption></figure>"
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
    if getattr(report, "runs_only", False):
        parts.append(f'<p class="meta">{esc(RUNS_ONLY_NOTE)}.</p>')
    on_hours = getattr(report, "crossover_hours", None)
    if on_hours is not None:  # task mode: the same test on mission time
        parts.append(
            f"<p>On mission time (every run seen at each time bin's end): "
            f"{esc(on_hours.verdict())}: {esc(on_hours.reason)}</p>"
        )
    return "\n".join(parts)


def _stop_html(report: Report) -> str:
    """The report's line on ``stop:`` (the terminal summary's, ``stop_line``)."""
    from analysis.report_text import stop_line

    line = stop_line(report, bold=False)
    return f"<p>{esc(line)}.</p>" if line else ""


def study_page(
    folder: Path, report: Report, paired: pd.DataFrame | None = None, extra: Sequence[str] = ()
) -> str:
    """The HTML text of a study folder's report."""
    name, scenario = _scenario_html(folder)
    summary = report.summary
    if paired is None:  # the folder's paired.csv, else the report's own table
        paired = read_paired(folder)
        paired = paired if paired is not None else report.paired
    runs = int(summary["runs"].max()) if "runs" in summary and len(summary) else 0
    lead = getattr(report, "primary", None)
    ranked = summary_view(report)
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
    body.append(table_html(ranked, cards=True))
    stopping = _stop_html(report)
    if stopping:
        body.append(stopping)
    if report.letters:
        body.append(f'<p class="meta">{esc(TUKEY_NOTE)}.</p>')
    if paired is not None:
        paired, against = paired_view(ranked_paired(paired, report.summary))
        body += [f"<h2>Paired comparison{esc(against)}</h2>", table_html(paired, cards=True)]
    body.append(_statistics_html(report))
    body += list(extra)
    body += ["<h2>Figures</h2>", figures_html(figure_files(folder / "figures"))]
    return page(f"{name}: mission-sim report", "\n".join(body))


def summary_view(report: Report) -> pd.DataFrame:
    """The summary as the page shows it: ranked by the primary metric, rank first, the
    Tukey letters beside each policy."""
    summary = report.summary
    if "rank" not in summary:
        return summary
    ranked = summary.sort_values("rank", kind="stable")
    # the rank, the policy and the primary metric first: on screen without scrolling
    lead = lead_column(report)
    first = ["rank", POLICY]
    if lead is not None and lead[0] == "tasks/run":
        first += [c for c in ("tasks_per_run", "tasks_ci_low", "tasks_ci_high") if c in ranked]
    elif lead is not None:
        ranked = ranked.assign(**{lead[0]: ranked[POLICY].astype(str).map(lead[1])})
        first.append(lead[0])
    ranked = ranked[[*first, *[c for c in ranked.columns if c not in first]]]
    if report.letters:
        ranked = ranked.assign(Tukey=[report.letters.get(str(p), "") for p in ranked[POLICY]])
    return ranked.reset_index(drop=True)


#: the paired table's metrics as the page names them
METRIC_WORDS = {"final_cum_regret": "final regret", "total_reward": "total reward"}


def paired_view(paired: pd.DataFrame) -> tuple[pd.DataFrame, str]:
    """The paired table as the page shows it, and the heading's tail: a reference
    common to every row goes into the heading, an empty note column goes, metrics
    are named in words."""
    against = ""
    if "reference" in paired and paired["reference"].nunique() == 1:
        against = f": policy \u2212 {paired['reference'].iloc[0]}, per run"
        paired = paired.drop(columns=["reference"])
    if "note" in paired and not (paired["note"].astype("string").fillna("") != "").any():
        paired = paired.drop(columns=["note"])
    if "metric" in paired:
        paired = paired.assign(metric=paired["metric"].map(lambda m: METRIC_WORDS.get(m, m)))
    return paired, against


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
    from analysis.timeline import timeline_section

    folder = Path(folder)
    extra = outcome_tables(report, scenario)
    policies = [str(p) for p in summary_view(report)[POLICY]]
    if not getattr(report, "runs_only", False):  # the timeline needs the run's requests
        extra.append(timeline_section(folder, scenario or {}, policies))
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
        if "rank" in block:  # as a study's page: ranked, rank first, cards on a phone
            block = block.sort_values("rank", kind="stable")
            block = block[["rank", *[c for c in block.columns if c != "rank"]]]
        name, scenario = _scenario_html(sub)
        body = [
            f'<nav><a href="../{REPORT_FILE}">\u2190 sweep index</a></nav>',
            f"<h1>{esc(name)}: cell {esc(cell)}</h1>",
            "<h2>Scenario</h2>",
            scenario,
            "<h2>Summary</h2>",
            table_html(block, cards=True),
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
        table_html(
            cells.drop(columns=["crossover", "reason"], errors="ignore")
            if getattr(report, "runs_only", False)
            else cells
        ),
    ]
    if report.fit is not None:
        body.append(f"<p>Scaling fit: {esc(report.fit.text())}</p>")
    if getattr(report, "runs_only", False):
        body.append(f'<p class="meta">{esc(RUNS_ONLY_NOTE)}.</p>')
    if report.regimes is not None and len(report.regimes):
        shown = ["cell", "primary", "winner", "best", "runner_up", "compared", "reference"]
        shown += ["difference", "difference_ci_low", "difference_ci_high"]
        shown += ["runs", "runs_asked", "stop_reason"]
        body += [
            "<h2>Regimes</h2>",
            "<p>Per cell: the winner by the primary metric (tie: the paired 95% CI of the "
            "best against the second best holds 0) and the paired difference of the compared "
            "policy from the reference; every policy's value is in sweep.csv.</p>",
            table_html(report.regimes[[c for c in shown if c in report.regimes]]),
            _stop_html(report),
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
