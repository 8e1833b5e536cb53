"""``mission-sim analyze``: a result folder's report, summary and figures from its
ledgers alone (also the last step of ``run``)."""

from __future__ import annotations

import argparse
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console

from mission.cli.shared import EXIT_BAD_INPUT, file_error, interrupt_code, say, stopped

if TYPE_CHECKING:
    from analysis.figure_files import Drawer


def add_commands(sub) -> dict[str, Callable]:
    ana = sub.add_parser("analyze", help="analyse a result folder from its ledgers alone")
    ana.add_argument("result", type=Path)
    ana.add_argument("--no-figures", action="store_true")
    ana.add_argument(
        "--no-report", action="store_true", help="skip writing report.html (the HTML report)"
    )
    ana.add_argument(
        "--overwrite",
        action="store_true",
        # no file names from ledger.contract here: importing it brings in pandas,
        # which validate, schema and policies do not need
        help="replace a summary.csv that differs (default: write summary.analyze.csv beside it)",
    )
    return {"analyze": analyze_command}


def analyze_folder(
    folder: Path,
    out: Console,
    figures: bool,
    kept: dict | None = None,
    own: bool = True,
    report_page: bool = True,
    drawer: Drawer | None = None,
    ready: Callable[[], None] | None = None,
) -> None:
    """Report, summary.csv, figures and report.html; ``kept``: the study's columns in memory, if any.

    Without them, a study's ledger is read once, a group of runs at a time, for both
    the report and the figures, and checked on the way (``ledger.checked.LedgerError``
    if it cannot be trusted, before anything is printed or written). ``own``: the
    summary is the study's own (a run writing it, or ``analyze --overwrite``);
    otherwise a summary.csv with other contents is left as it is and the summary
    goes beside it, into ``SUMMARY_BESIDE_FILE``. ``drawer``: where the figures are
    drawn (default: worker processes started now, one per core). ``ready``: called
    once the statistics are computed and before anything is printed, drawn or
    written; it raises when the results must not be published (a study whose ledger
    is still being joined: the ledger first, then its results).
    """
    from analysis.figure_files import Drawer, parallel_drawer

    mine = drawer is None
    if drawer is None:
        drawer = parallel_drawer() if figures else Drawer()
    try:
        report, paths = _analyze_and_draw(folder, out, figures, kept, own, drawer, ready)
    finally:
        if mine:
            drawer.close()
    if paths:
        out.print(f"{len(paths)} figure file(s) written to {folder}", highlight=False)
    if report_page:
        from analysis.html_report import write_report

        pages = write_report(folder, report)
        out.print(f"report: {pages[-1]}", highlight=False)


def _analyze_and_draw(
    folder: Path,
    out: Console,
    figures: bool,
    kept: dict | None,
    own: bool,
    drawer: Drawer,
    ready: Callable[[], None] | None = None,
):
    import analysis
    from analysis.digest import digest_frame, read_digest
    from analysis.figure_files import clear_staging, publish_staged
    from analysis.figures import draw_study_figures, draw_test_figure, draw_trace_figure
    from ledger.read import frame_from_columns, is_sweep

    settings = analysis_settings(folder)
    # the study's own columns are not checked like a ledger file (which may be refused
    # before anything is written): the trace figure, from trace.csv alone, is drawn
    # while they are digested
    early_trace = figures and kept is not None and ready is None
    if early_trace:
        draw_trace_figure(drawer, folder)
    if kept is not None:
        digest = digest_frame(frame_from_columns(kept))
    else:
        digest = None if is_sweep(folder) else read_digest(folder)
    if ready is not None:
        # computed and drawn while the ledger is joined, published only once it is
        # whole: the figures go to a hidden staging folder first
        staging = clear_staging(folder) if figures else folder / "figures"
        if figures and digest is not None:
            draw_study_figures(drawer, folder, digest, out=staging, trace=True, **settings)
        report = analysis.analyze(folder, digest=digest, **settings)
        if figures and digest is not None:
            draw_test_figure(drawer, digest, staging, report.anova, report.tukey)
        try:
            ready()
        except BaseException:
            drawer.close()
            if figures:
                clear_staging(folder)
            raise
        _publish(folder, out, report, own)
        if not figures or digest is None:
            return report, []
        return report, publish_staged(drawer.paths(), staging, folder / "figures")
    if figures and digest is not None:
        # drawn by the workers while the statistics are computed and printed
        draw_study_figures(drawer, folder, digest, trace=not early_trace, **settings)
    report = _report(folder, out, digest, own, settings)
    if not figures:
        return report, []
    if digest is None:  # a sweep: its figures need every cell's digest, read in turn
        return report, analysis.write_figures(folder, report=report, drawer=drawer, **settings)
    draw_test_figure(drawer, digest, folder / "figures", report.anova, report.tukey)
    return report, drawer.paths()


def _report(folder: Path, out: Console, digest, own: bool, settings: dict):
    """The analysis printed, and summary.csv, paired.csv and anova.csv written."""
    import analysis

    report = analysis.analyze(folder, digest=digest, **settings)
    return _publish(folder, out, report, own)


def _publish(folder: Path, out: Console, report, own: bool):
    """``report`` printed, and its summary.csv, paired.csv and anova.csv written."""
    from analysis.report_text import render
    from analysis.tables import summary_matches
    from ledger.contract import SUMMARY_BESIDE_FILE, SUMMARY_FILE
    from ledger.files import atomic_write

    render(report, out)
    summary = getattr(report, "summary", None)
    if summary is not None:
        target = folder / SUMMARY_FILE
        if not own:
            same = summary_matches(summary, target)
            if same:
                target = None  # the study's file says the same: left untouched
            elif same is False:
                target = folder / SUMMARY_BESIDE_FILE
                say(
                    f"{folder / SUMMARY_FILE} differs from the summary recomputed from the "
                    f"ledger and is kept as it is; the recomputed summary is in {target} "
                    f"(replace {SUMMARY_FILE} with: mission-sim analyze {folder} --overwrite)"
                )
        if target is not None:
            atomic_write(target, summary.to_csv(index=False, lineterminator="\n"))
    # paired.csv and anova.csv: derived from the ledger alone, always rewritten
    statistics = getattr(report, "statistics_files", None)
    for name, text in (statistics() if statistics is not None else {}).items():
        atomic_write(folder / name, text)
    return report


def analysis_settings(folder: Path) -> dict:
    """The scenario's ``analysis`` block (crossover pair, z), from the saved resolved file.

    Only the YAML is read (no validation), so an analyst's folder of CSVs with a
    hand-edited or missing scenario file still analyses with the defaults.
    """
    import yaml

    from ledger.contract import RESOLVED_SCENARIO_FILE

    resolved = folder / RESOLVED_SCENARIO_FILE
    try:
        block = (yaml.safe_load(resolved.read_text()) or {}).get("analysis") or {}
    except (OSError, yaml.YAMLError, AttributeError):
        return {}
    if not isinstance(block, dict):
        return {}
    from analysis.primary import PREDATES

    if "primary" not in block and resolved.is_file():
        # a folder written before analysis.primary existed keeps the ranking it had
        block = {**block, "primary": PREDATES}
    names = {
        "crossover_policy": "policy",
        "crossover_reference": "reference",
        "z": "z",
        "min_runs_per_event": "min_runs",
        "primary": "primary",
    }
    return {names[k]: v for k, v in block.items() if k in names and v is not None}


def analyze_command(args: argparse.Namespace, out: Console, err: Console) -> int:
    from ledger.contract import LEDGER_FILE
    from mission.study import StudyError, lock_folder

    result = args.result
    if not result.exists():
        say(f"{result}: no such result folder")
        return EXIT_BAD_INPUT
    if not result.is_dir():
        say(
            f"{result}: a file, not a result folder (analyze takes the folder a study "
            f"wrote, the one holding {LEDGER_FILE}: mission-sim analyze {result.parent})"
        )
        return EXIT_BAD_INPUT
    # it writes summary.csv and figures: not while a study writes this folder
    try:
        lock = lock_folder(result, study=False)
    except StudyError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    try:
        return _analyze_locked(args, result, out)
    finally:
        lock.release()


def _analyze_locked(args: argparse.Namespace, result: Path, out: Console) -> int:
    from ledger.checked import LedgerError
    from ledger.contract import LEDGER_NAMES, PARTS_DIR, SWEEP_FILE, ledger_in, runs_only
    from ledger.read import is_sweep

    if not is_sweep(result) and ledger_in(result) is None and not runs_only(result):
        hint = (
            f"; its finished runs are under {PARTS_DIR}/ (the study did not finish: continue "
            f"it with --resume: mission-sim resume {shlex.quote(str(result))})"
            if (result / PARTS_DIR).is_dir()
            else ""
        )
        say(f"{result}: no {', '.join(LEDGER_NAMES)} or {SWEEP_FILE}: not a result folder{hint}")
        return EXIT_BAD_INPUT
    try:
        analyze_folder(
            result,
            out,
            figures=not args.no_figures,
            own=args.overwrite,
            report_page=not args.no_report,
        )
    except LedgerError as exc:
        say(f"{exc}; nothing analysed (the ledger is refused, not repaired)")
        return EXIT_BAD_INPUT
    except (FileNotFoundError, ValueError) as exc:
        say(f"{result}: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:
        say(f"{result}: {file_error(exc)}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        say(
            f"{stopped(exc)} during the analysis; the ledgers are untouched; "
            f"run it again with: mission-sim analyze {shlex.quote(str(result))}"
        )
        return interrupt_code(exc)
    return 0
