"""``mission-sim run`` and ``mission-sim resume``: a study, then its analysis."""

from __future__ import annotations

import argparse
import contextlib
import importlib
import logging
import os
import shlex
import time
from collections.abc import Callable
from pathlib import Path

from rich.console import Console

from analysis.figure_files import Drawer, parallel_drawer
from ledger.contract import LEDGER_FORMATS
from mission.cli import analyze as analyze_command
from mission.cli.shared import (
    EXIT_BAD_INPUT,
    EXIT_FAILED_RUNS,
    ignoring_sigint,
    incomplete,
    interrupt_code,
    resume_hint,
    say,
    stopped,
)
from mission.config import expand_sweep, load_scenario


def add_commands(sub) -> dict[str, Callable]:
    run = sub.add_parser("run", help="run a scenario (the default command)")
    run.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        help="scenario YAML file (with --resume --out DIR: omit it, DIR's own is used)",
    )
    run.add_argument("--runs", type=int, help="number of Monte Carlo runs (overrides the file)")
    run.add_argument("--seed", type=int, help="study seed (overrides the file)")
    run.add_argument(
        "--format",
        choices=LEDGER_FORMATS,
        help="ledger format: csv (default) or parquet (overrides output.format of the file)",
    )
    run.add_argument("--out", type=Path, help="output folder (default results/<scenario name>)")
    run.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    run.add_argument("--resume", action="store_true", help="run only the runs missing from --out")
    run.add_argument("--force", action="store_true", help="overwrite another study's results")
    run.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    run.add_argument("--no-figures", action="store_true", help="skip writing figures")
    run.add_argument(
        "--ignore-memory",
        action="store_true",
        help="run even when the study's estimated memory exceeds what is available",
    )
    res = sub.add_parser(
        "resume", help="continue the study in a results folder, with its own scenario and settings"
    )
    res.add_argument("folder", type=Path, help="the study's output folder")
    res.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    res.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    res.add_argument("--no-figures", action="store_true", help="skip writing figures")
    res.add_argument(
        "--ignore-memory",
        action="store_true",
        help="run even when the study's estimated memory exceeds what is available",
    )
    res.add_argument(
        "--force",
        action="store_true",
        help="rerun the runs of a finished ledger whose files no longer match its record",
    )
    return {"run": run_command, "resume": resume_command}


def resume_command(args: argparse.Namespace, out: Console, err: Console) -> int:
    """``resume DIR`` is ``run --resume --out DIR`` with the folder's own scenario."""
    args = argparse.Namespace(**vars(args), scenario=None, out=args.folder, resume=True)
    args.runs = args.seed = args.format = None
    return run_command(args, out, err)


def _overrides(args: argparse.Namespace) -> dict:
    overrides = {}
    if args.runs is not None:
        overrides["runs"] = args.runs
    if args.seed is not None:
        overrides["seed"] = args.seed
    if getattr(args, "format", None) is not None:
        overrides["output.format"] = args.format
    return overrides


def run_command(args: argparse.Namespace, out: Console, err: Console) -> int:
    if args.jobs is not None and args.jobs < 1:
        say(f"--jobs: got {args.jobs} (expected a whole number >= 1)")
        return EXIT_BAD_INPUT
    source = args.scenario
    if source is None:
        if not (args.resume and args.out):
            say(
                "a scenario file is needed (to continue a study instead: "
                "mission-sim resume DIR, or --resume --out DIR)"
            )
            return EXIT_BAD_INPUT
        source = args.out / "scenario.resolved.yaml"
        if not source.is_file():
            say(
                f"{args.out}: no scenario.resolved.yaml here "
                "(expected the output folder of a mission-sim study to resume)"
            )
            return EXIT_BAD_INPUT
    if args.scenario is None:
        # the folder's own scenario: a field an earlier version did not write means
        # that version's behaviour, so the study resumes as it was run
        from mission.config.loading import load_saved_scenario

        scenario = load_saved_scenario(source, _overrides(args))
    else:
        scenario = load_scenario(source, _overrides(args))
    return run_scenario(args, scenario, source, out)


def run_scenario(args: argparse.Namespace, scenario, source: object, out: Console) -> int:
    """The study of a loaded ``scenario`` (``source``: where it came from, for messages)
    into ``args.out`` (default: its output.dir or results/<name>), then its analysis:
    what ``mission-sim run`` does once the scenario is read, and what ``mission.run``
    and ``mission.run_study`` call. Returns the exit code."""
    from mission.study import StudyError, lock_folder

    folder = args.out or Path(scenario.output.dir or Path("results") / scenario.name)
    if args.out is None:
        # the file chose the folder: it must stay below the current one, links included
        from ledger.links import leaves_folder

        why = leaves_folder(folder, Path.cwd())
        if why is not None:
            field = "output.dir" if scenario.output.dir else "the default folder"
            say(
                f"{source}: {field} {why} (expected a folder below the current one; "
                "remove the link, or choose the folder with --out)"
            )
            return EXIT_BAD_INPUT
    if not (args.ignore_memory or args.scheduler):
        # said before anything is written: a study that cannot fit would run for hours
        # and then be killed by the OS (a Dask cluster's memory is its own)
        problem = _memory_problem(scenario, args.jobs)
        if problem is not None:
            say(f"{source}: {problem}")
            return EXIT_BAD_INPUT
    # held across the study and its analysis (which writes summary.csv and figures)
    try:
        lock = lock_folder(folder)
    except StudyError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    try:
        # the figure workers' forkserver starts before the runs: its imports (matplotlib,
        # the figure modules) are done by the time the figures are drawn
        with Drawer() if args.no_figures else parallel_drawer() as drawer:
            return _run_locked(args, scenario, folder, out, drawer)
    finally:
        lock.release()


def _memory_problem(scenario, jobs: int | None) -> str | None:
    from ledger.read import DIGEST_COLUMNS
    from mission.memory import available_memory, estimate_memory, memory_problem

    runs_only = scenario.output.keep == "runs"  # its analysis reads runs.csv, not columns
    keep = () if scenario.sweep is not None or runs_only else DIGEST_COLUMNS
    return memory_problem(estimate_memory(scenario, jobs, keep), available_memory())


def _run_locked(
    args: argparse.Namespace, scenario, folder: Path, out: Console, drawer: Drawer
) -> int:
    from mission.study import StudyError, StudyIncomplete, WorkersGone, finished_runs, run_study

    hint = resume_hint(folder, args.scheduler)
    connected = _connect(args.scheduler)
    if isinstance(connected, int):
        return connected
    client, executor = connected
    started = time.perf_counter()
    progress, on_progress = _progress(out)
    if executor is not None or (args.jobs or os.cpu_count() or 1) > 1:
        on_progress = _statistics_imported_meanwhile(on_progress)
    # the analysis columns come back from the workers too: the analysis then need
    # not parse the ledger just written (a 500-run ledger is 1.2 GB of text)
    from ledger.read import DIGEST_COLUMNS

    runs_only = scenario.output.keep == "runs"  # its analysis reads runs.csv, not columns
    keep = () if scenario.sweep is not None or runs_only else DIGEST_COLUMNS
    total = sum(c.scenario.runs for c in expand_sweep(scenario))
    try:
        with progress:
            report = run_study(
                scenario,
                folder,
                jobs=args.jobs,
                executor=executor,
                resume=args.resume,
                force=args.force,
                on_progress=on_progress,
                keep=keep,
                background=True,
                on_notice=say,
            )
    except StudyError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    except StudyIncomplete as exc:
        return incomplete(exc, hint)
    except WorkersGone as exc:
        with ignoring_sigint():
            kept = finished_runs(scenario, folder)
        say(
            f"{exc}: {kept} of {total} run(s) finished and kept in {folder}; "
            f"once the cluster has workers again, continue with: {hint}"
        )
        return EXIT_FAILED_RUNS
    except KeyboardInterrupt as exc:
        with ignoring_sigint():  # a second Ctrl-C must not cut this short
            kept = finished_runs(scenario, folder)
        word = stopped(exc)
        if kept >= total:
            say(f"{word} after all {total} run(s) finished; results are in {folder}")
        else:
            say(
                f"{word}: {kept} of {total} run(s) finished and kept in {folder}; "
                f"continue with: {hint}"
            )
        return interrupt_code(exc)
    finally:
        if client is not None:
            client.close()
    elapsed = time.perf_counter() - started
    out.print(
        f"{report.runs_done - report.runs_resumed} run(s) in {elapsed:.1f} s"
        + (f" ({report.runs_resumed} resumed)" if report.runs_resumed else "")
        + f" -> {folder}",
        highlight=False,
    )
    code = _say_failures(report, folder, hint)
    if code is not None:
        return code
    return _analyze_study(args, report, folder, out, hint, drawer)


def _connect(address: str | None):
    """(client, executor) for ``--scheduler ADDRESS`` ((None, None) without one), or the
    exit code when it cannot be used. Only the user chooses a scheduler (a scenario's
    executor.dask is refused at validate): connecting runs what the scheduler sends."""
    if not address:
        return None, None
    try:
        from distributed import Client
    except ImportError:
        say("a Dask scheduler needs the 'dask' extra: pip install 'mission-sim[dask]'")
        return EXIT_BAD_INPUT
    try:
        client = Client(address)
    except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address
        say(f"--scheduler {address}: cannot connect to a Dask scheduler there ({exc})")
        return EXIT_BAD_INPUT
    _dask_logs_without_tracebacks()
    return client, client.get_executor()


def _say_failures(report, folder: Path, hint: str) -> int | None:
    """Say which runs crashed or failed; the exit code when no run succeeded, else None."""
    from mission.study import StudyIncomplete

    for cell, run, exit_code in report.crashes:
        code = f" (exit code {exit_code})" if exit_code is not None else ""
        say(
            f"a worker process died{code} while running run {run}{' of cell ' + cell if cell else ''}"
        )
    # one line per distinct error: a mistake that fails every run is said once
    by_error: dict[str, list[str]] = {}
    for cell, run, error in report.failures:
        by_error.setdefault(error, []).append(f"{run}{' of cell ' + cell if cell else ''}")
    for error, runs in by_error.items():
        if len(runs) == 1:
            say(f"run {runs[0]} failed: {error}")
        else:
            shown = ", ".join(runs[:10]) + (f" and {len(runs) - 10} more" if len(runs) > 10 else "")
            say(f"{len(runs)} runs failed ({shown}): {error}")
    if report.failures and report.runs_done == 0:
        try:
            with ignoring_sigint():
                report.check()  # failed_runs.csv written
        except StudyIncomplete as exc:
            return incomplete(exc, hint)
        if len(by_error) == 1:
            say(
                f"every run failed with the same error (listed in {folder / 'failed_runs.csv'}); "
                "no ledger was written. Rerunning would fail the same way: fix the cause first"
            )
        else:
            say(
                f"every run failed (listed in {folder / 'failed_runs.csv'}); no ledger was "
                f"written. Retry them with: {hint}"
            )
        return EXIT_FAILED_RUNS
    if report.failures:
        from ledger.contract import FAILED_RUNS_FILE

        say(
            f"{len(report.failures)} run(s) failed (listed in {FAILED_RUNS_FILE}); the other runs' "
            f"results are kept. Retry them with: {hint}"
        )
    return None


def _analyze_study(
    args: argparse.Namespace, report, folder: Path, out: Console, hint: str, drawer: Drawer
) -> int:
    """The study's own analysis (from the columns kept in memory when it has them),
    then success only if every ledger matches its manifest."""
    from ledger.checked import LedgerError
    from mission.study import StudyIncomplete

    kept = report.take_kept()
    if kept is None:
        try:
            report.check()  # the analysis reads the ledger: it must be whole
        except StudyIncomplete as exc:
            return incomplete(exc, hint)
    # with the kept columns the statistics are computed while the ledger is joined, but
    # nothing is printed or written before the ledger is whole: results are published
    # only beside the ledger they come from (report.check raises StudyIncomplete)
    ready = report.check if kept is not None else None
    try:
        analyze_command.analyze_folder(
            folder, out, figures=not args.no_figures, kept=kept, drawer=drawer, ready=ready
        )
    except StudyIncomplete as exc:
        return incomplete(exc, hint)
    except LedgerError as exc:
        # a ledger the study wrote but its own checks refuse (a sweep's cells are read
        # back from disk): report no numbers from it
        say(
            f"{exc}; the study's ledger was refused by its analysis, so no results are "
            f"reported (the files are kept in {folder})"
        )
        return EXIT_FAILED_RUNS
    except KeyboardInterrupt as exc:
        with ignoring_sigint():  # let the ledger be finished
            report.wait()
        say(
            f"{stopped(exc)} during the analysis; the study's results are complete in {folder}; "
            f"analyse them with: mission-sim analyze {shlex.quote(str(folder))}"
        )
        return interrupt_code(exc)
    finally:
        report.wait()
    try:
        report.check()  # success only if every ledger matches its manifest
    except StudyIncomplete as exc:
        return incomplete(exc, hint)
    return EXIT_FAILED_RUNS if report.failures else 0


class _NoTraceback:
    """A logging filter that keeps a record's message and drops its traceback."""

    def filter(self, record) -> bool:
        record.exc_info = record.exc_text = record.stack_info = None
        return True


def _dask_logs_without_tracebacks() -> None:
    """Dask logs each lost connection with the traceback of its networking code; the
    study says what happened and what to do, so its log lines keep only their message."""
    for handler in logging.getLogger("distributed").handlers:
        if not any(isinstance(f, _NoTraceback) for f in handler.filters):
            handler.addFilter(_NoTraceback())


#: what the analysis after a study imports first: the digest. Not scipy.stats (the
#: ANOVA, Tukey and Wilcoxon): its second of CPU here would be taken from the runs'
#: workers; it is imported after the runs, by the tests that need it
#: scipy.stats too: about a second, imported after the runs it was most of the wait for
#: the first table (Tukey HSD)
_STATISTICS = ("analysis.digest", "scipy.stats")


def _statistics_imported_meanwhile(
    update: Callable[[int, int], None] | None,
) -> Callable[[int, int], None]:
    """``update``, and once the first run is in from the workers, the analysis' imports
    (CPU that would otherwise follow the last run, when nothing else runs beside it).

    Here, in the main thread between two results, the import cannot overlap a fork: the
    study's pools fork their workers from this thread too (a fork while another thread
    imports could leave a child waiting forever on the import's lock). The first call
    (the runs already done, before any pool exists) only sets the count to beat.
    """
    before: list[int] = []

    def on_progress(done: int, total: int) -> None:
        if update is not None:
            update(done, total)
        if not before:
            before.append(done)
        elif len(before) == 1 and done > before[0]:
            before.append(done)
            for module in _STATISTICS:
                importlib.import_module(module)

    return on_progress


def _progress(console: Console):
    """A rich progress bar on a terminal; nothing elsewhere (CI logs stay clean)."""
    if not console.is_terminal:
        return contextlib.nullcontext(), None
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeRemainingColumn

    progress = Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )
    task = progress.add_task("runs", total=None)

    def update(done: int, total: int) -> None:
        progress.update(task, completed=done, total=total)

    return progress, update
