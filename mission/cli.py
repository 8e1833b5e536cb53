"""The ``mission-sim`` command.

    mission-sim SCENARIO.yaml [--runs N] [--seed S] [--out DIR] [--jobs J]
                              [--resume] [--force] [--scheduler ADDR] [--no-figures]
    mission-sim resume DIR [--jobs J] [--scheduler ADDR] [--no-figures]
    mission-sim validate SCENARIO.yaml [MORE.yaml ...]
    mission-sim schema
    mission-sim policies
    mission-sim analyze RESULT_DIR [--no-figures] [--overwrite]

Exit codes: 0 done; 1 some runs failed or the study is incomplete; 2 bad input
(scenario, options, output folder, a folder another study holds); 130 interrupted
(SIGINT) and 143 terminated (SIGTERM): finished runs are kept, continue with
``mission-sim resume DIR``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import shlex
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from rich.console import Console
from rich.table import Table

from mission.config import ScenarioError, expand_sweep, json_schema, load_scenario

COMMANDS = ("run", "resume", "validate", "schema", "policies", "analyze")
EXIT_FAILED_RUNS, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 1, 2, 130, 143


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own exit code 2 is ours for bad input too
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"mission-sim: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="mission-sim", description="Robots on a Mars mission: whom to ask for help."
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    run = sub.add_parser("run", help="run a scenario (the default command)")
    run.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        help="scenario YAML file (with --resume --out DIR: omit it, DIR's own is used)",
    )
    run.add_argument("--runs", type=int, help="number of Monte Carlo runs (overrides the file)")
    run.add_argument("--seed", type=int, help="study seed (overrides the file)")
    run.add_argument("--out", type=Path, help="output folder (default results/<scenario name>)")
    run.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    run.add_argument("--resume", action="store_true", help="run only the runs missing from --out")
    run.add_argument("--force", action="store_true", help="overwrite another study's results")
    run.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    run.add_argument("--no-figures", action="store_true", help="skip writing figures")
    res = sub.add_parser(
        "resume", help="continue the study in a results folder, with its own scenario and settings"
    )
    res.add_argument("folder", type=Path, help="the study's output folder")
    res.add_argument("--jobs", type=int, help="worker processes (default: all cores)")
    res.add_argument("--scheduler", help="Dask scheduler address, e.g. tcp://host:8786")
    res.add_argument("--no-figures", action="store_true", help="skip writing figures")
    val = sub.add_parser("validate", help="check a scenario without running it")
    val.add_argument("scenario", type=Path, nargs="+", help="one or more scenario files")
    sub.add_parser("schema", help="print the JSON Schema of scenario files")
    sub.add_parser("policies", help="list registered policies with parameters and defaults")
    ana = sub.add_parser("analyze", help="analyse a result folder from its ledgers alone")
    ana.add_argument("result", type=Path)
    ana.add_argument("--no-figures", action="store_true")
    ana.add_argument(
        "--overwrite",
        action="store_true",
        # no file names from analysis.contract here: importing it brings in pandas,
        # which validate, schema and policies do not need
        help="replace a summary.csv that differs (default: write summary.analyze.csv beside it)",
    )
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] not in COMMANDS and argv[0] not in ("-h", "--help"):
        argv.insert(0, "run")  # also `mission-sim --resume --out DIR`
    args = build_parser().parse_args(argv)
    if args.command == "resume":
        args = argparse.Namespace(
            **vars(args), scenario=None, out=args.folder, resume=True, force=False
        )
        args.runs = args.seed = None
        args.command = "run"
    # rich wraps to 80 columns when output is not a terminal; tables need more
    out = Console() if sys.stdout.isatty() else Console(width=132)
    err = Console(stderr=True) if sys.stderr.isatty() else Console(stderr=True, width=132)
    try:
        with _sigterm_as_interrupt():
            return {
                "run": _run,
                "validate": _validate,
                "schema": _schema,
                "policies": _policies,
                "analyze": _analyze,
            }[args.command](args, out, err)
    except ScenarioError as exc:
        for problem in exc.problems:
            _say(str(problem))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        _say(f"{_stopped(exc)} (nothing was running)")
        return _interrupt_code(exc)


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises ``Terminated`` (a KeyboardInterrupt), so that a batch system
    stopping the command gets the clean-up and message Ctrl-C gets, and exit 143."""
    from mission.study import Terminated

    def terminated(signum: int, frame: object) -> None:
        raise Terminated

    import threading

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(
        signal.SIGTERM
    ) in (signal.SIG_IGN, None):
        yield
        return
    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _stopped(exc: BaseException) -> str:
    from mission.study import Terminated

    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"


def _interrupt_code(exc: BaseException) -> int:
    from mission.study import Terminated

    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def resume_hint(folder: Path, scheduler: str | None = None) -> str:
    """The command that continues the study in ``folder``, as it can be pasted.

    The folder holds the resolved scenario (with the runs and seed of any override),
    so nothing else needs repeating but the scheduler, which a folder must not choose.
    """
    hint = f"mission-sim --resume --out {shlex.quote(str(folder))}"
    return hint + (f" --scheduler {shlex.quote(scheduler)}" if scheduler else "")


def _say(message: str) -> None:
    """One diagnostic line on stderr, unwrapped: rich would break ``FILE:LINE: ...``
    lines at the terminal width, and editors and tests match them whole."""
    print(message, file=sys.stderr, flush=True)


def _overrides(args: argparse.Namespace) -> dict:
    overrides = {}
    if args.runs is not None:
        overrides["runs"] = args.runs
    if args.seed is not None:
        overrides["seed"] = args.seed
    return overrides


def _run(args: argparse.Namespace, out: Console, err: Console) -> int:
    from mission.study import StudyError, lock_folder

    if args.jobs is not None and args.jobs < 1:
        _say(f"--jobs: got {args.jobs} (expected a whole number >= 1)")
        return EXIT_BAD_INPUT
    source = args.scenario
    if source is None:
        if not (args.resume and args.out):
            _say(
                "a scenario file is needed (to continue a study instead: "
                "mission-sim resume DIR, or --resume --out DIR)"
            )
            return EXIT_BAD_INPUT
        source = args.out / "scenario.resolved.yaml"
        if not source.is_file():
            _say(
                f"{args.out}: no scenario.resolved.yaml here "
                "(expected the output folder of a mission-sim study to resume)"
            )
            return EXIT_BAD_INPUT
    scenario = load_scenario(source, _overrides(args))
    folder = args.out or Path(scenario.output.dir or Path("results") / scenario.name)
    # held across the study and its analysis (which writes summary.csv and figures)
    try:
        lock = lock_folder(folder)
    except StudyError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    try:
        return _run_locked(args, scenario, folder, out)
    finally:
        lock.release()


def _run_locked(args: argparse.Namespace, scenario, folder: Path, out: Console) -> int:
    from mission.study import StudyError, StudyIncomplete, WorkersGone, finished_runs, run_study

    hint = resume_hint(folder, args.scheduler)
    executor = None
    # only the user chooses a scheduler (a scenario's executor.dask is refused at
    # validate): connecting runs what the scheduler sends
    address = args.scheduler
    client = None
    if address:
        try:
            from distributed import Client
        except ImportError:
            _say("a Dask scheduler needs the 'dask' extra: pip install 'mission-sim[dask]'")
            return EXIT_BAD_INPUT
        try:
            client = Client(address)
        except (OSError, ValueError, TypeError) as exc:  # unreachable, or not an address
            _say(f"--scheduler {address}: cannot connect to a Dask scheduler there ({exc})")
            return EXIT_BAD_INPUT
        executor = client.get_executor()
        _dask_logs_without_tracebacks()
    started = time.perf_counter()
    progress, on_progress = _progress(out)
    # the analysis columns come back from the workers too: the analysis then need
    # not parse the ledger just written (a 500-run ledger is 1.2 GB of text)
    from analysis.load import DIGEST_COLUMNS

    keep = () if scenario.sweep is not None else DIGEST_COLUMNS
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
                on_notice=_say,
            )
    except StudyError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    except StudyIncomplete as exc:
        return _incomplete(exc, hint)
    except WorkersGone as exc:
        with _ignoring_sigint():
            kept = finished_runs(scenario, folder)
        _say(
            f"{exc}: {kept} of {total} run(s) finished and kept in {folder}; "
            f"once the cluster has workers again, continue with: {hint}"
        )
        return EXIT_FAILED_RUNS
    except KeyboardInterrupt as exc:
        with _ignoring_sigint():  # a second Ctrl-C must not cut this short
            kept = finished_runs(scenario, folder)
        word = _stopped(exc)
        if kept >= total:
            _say(f"{word} after all {total} run(s) finished; results are in {folder}")
        else:
            _say(
                f"{word}: {kept} of {total} run(s) finished and kept in {folder}; "
                f"continue with: {hint}"
            )
        return _interrupt_code(exc)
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
    for cell, run, exit_code in report.crashes:
        code = f" (exit code {exit_code})" if exit_code is not None else ""
        _say(
            f"a worker process died{code} while running run {run}{' of cell ' + cell if cell else ''}"
        )
    # one line per distinct error: a mistake that fails every run is said once
    by_error: dict[str, list[str]] = {}
    for cell, run, error in report.failures:
        by_error.setdefault(error, []).append(f"{run}{' of cell ' + cell if cell else ''}")
    for error, runs in by_error.items():
        if len(runs) == 1:
            _say(f"run {runs[0]} failed: {error}")
        else:
            shown = ", ".join(runs[:10]) + (f" and {len(runs) - 10} more" if len(runs) > 10 else "")
            _say(f"{len(runs)} runs failed ({shown}): {error}")
    if report.failures and report.runs_done == 0:
        try:
            with _ignoring_sigint():
                report.check()  # failed_runs.csv written
        except StudyIncomplete as exc:
            return _incomplete(exc, hint)
        if len(by_error) == 1:
            _say(
                f"every run failed with the same error (listed in {folder / 'failed_runs.csv'}); "
                "no ledger was written. Rerunning would fail the same way: fix the cause first"
            )
        else:
            _say(
                f"every run failed (listed in {folder / 'failed_runs.csv'}); no ledger was "
                f"written. Retry them with: {hint}"
            )
        return EXIT_FAILED_RUNS
    if report.failures:
        from analysis.contract import FAILED_RUNS_FILE

        _say(
            f"{len(report.failures)} run(s) failed (listed in {FAILED_RUNS_FILE}); the other runs' "
            f"results are kept. Retry them with: {hint}"
        )
    kept = report.take_kept()
    if kept is None:
        try:
            report.check()  # the analysis reads the ledger: it must be whole
        except StudyIncomplete as exc:
            return _incomplete(exc, hint)
    from analysis.checked import LedgerError

    try:
        _analyze_folder(folder, out, figures=not args.no_figures, kept=kept)
    except LedgerError as exc:
        # a ledger the study wrote but its own checks refuse (a sweep's cells are read
        # back from disk): report no numbers from it
        _say(
            f"{exc}; the study's ledger was refused by its analysis, so no results are "
            f"reported (the files are kept in {folder})"
        )
        return EXIT_FAILED_RUNS
    except KeyboardInterrupt as exc:
        with _ignoring_sigint():  # let the ledger be finished
            report.wait()
        _say(
            f"{_stopped(exc)} during the analysis; the study's results are complete in {folder}; "
            f"analyse them with: mission-sim analyze {shlex.quote(str(folder))}"
        )
        return _interrupt_code(exc)
    finally:
        report.wait()
    try:
        report.check()  # success only if every ledger matches its manifest
    except StudyIncomplete as exc:
        return _incomplete(exc, hint)
    return EXIT_FAILED_RUNS if report.failures else 0


class _NoTraceback:
    """A logging filter that keeps a record's message and drops its traceback."""

    def filter(self, record) -> bool:
        record.exc_info = record.exc_text = record.stack_info = None
        return True


def _dask_logs_without_tracebacks() -> None:
    """Dask logs each lost connection with the traceback of its networking code; the
    study says what happened and what to do, so its log lines keep only their message."""
    import logging

    for handler in logging.getLogger("distributed").handlers:
        if not any(isinstance(f, _NoTraceback) for f in handler.filters):
            handler.addFilter(_NoTraceback())


def _incomplete(exc: Exception, hint: str) -> int:
    """The study's ledger is missing or partial: say what, and how to continue."""
    _say(f"{exc}; continue with: {hint}")
    return EXIT_FAILED_RUNS


@contextlib.contextmanager
def _ignoring_sigint() -> Iterator[None]:
    """Neither Ctrl-C nor SIGTERM cuts a short clean-up (or the final message) short."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield  # signals are only ever delivered to the main thread
        return
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in signals}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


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


def _analyze_folder(
    folder: Path, out: Console, figures: bool, kept: dict | None = None, own: bool = True
) -> None:
    """Report, summary.csv and figures; ``kept``: the study's columns in memory, if any.

    Without them, a study's ledger is read once, a group of runs at a time, for both
    the report and the figures, and checked on the way (``analysis.checked.LedgerError``
    if it cannot be trusted, before anything is printed or written). ``own``: the
    summary is the study's own (a run writing it, or ``analyze --overwrite``);
    otherwise a summary.csv with other contents is left as it is and the summary
    goes beside it, into ``SUMMARY_BESIDE_FILE``.
    """
    import analysis
    from analysis.contract import SUMMARY_BESIDE_FILE, SUMMARY_FILE
    from analysis.digest import digest_frame
    from analysis.load import frame_from_columns
    from analysis.report import render, summary_matches
    from mission.ledger import atomic_write

    settings = _analysis_settings(folder)
    digest = digest_frame(frame_from_columns(kept)) if kept is not None else None
    report = analysis.analyze(folder, digest=digest, **settings)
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
                _say(
                    f"{folder / SUMMARY_FILE} differs from the summary recomputed from the "
                    f"ledger and is kept as it is; the recomputed summary is in {target} "
                    f"(replace {SUMMARY_FILE} with: mission-sim analyze {folder} --overwrite)"
                )
        if target is not None:
            atomic_write(target, summary.to_csv(index=False, lineterminator="\n"))
    if figures:
        paths = analysis.write_figures(folder, report=report, **settings)
        if paths:
            out.print(f"{len(paths)} figure file(s) written to {folder}", highlight=False)


def _analysis_settings(folder: Path) -> dict:
    """The scenario's ``analysis`` block (crossover pair, z), from the saved resolved file.

    Only the YAML is read (no validation), so an analyst's folder of CSVs with a
    hand-edited or missing scenario file still analyses with the defaults.
    """
    import yaml

    from analysis.contract import RESOLVED_SCENARIO_FILE

    resolved = folder / RESOLVED_SCENARIO_FILE
    try:
        block = (yaml.safe_load(resolved.read_text()) or {}).get("analysis") or {}
    except (OSError, yaml.YAMLError, AttributeError):
        return {}
    names = {"crossover_policy": "policy", "crossover_reference": "reference", "z": "z"}
    return {names[k]: v for k, v in block.items() if k in names and v is not None}


def _validate(args: argparse.Namespace, out: Console, err: Console) -> int:
    status = 0
    for path in args.scenario:
        # each file is reported whole (every problem), then the next one
        try:
            scenario = load_scenario(path)
            cells = expand_sweep(scenario)
        except ScenarioError as exc:
            for problem in exc.problems:
                _say(str(problem))
            status = EXIT_BAD_INPUT
            continue
        extra = f", sweep of {len(cells)} cells" if scenario.sweep else ""
        print(
            f"{path}: ok ({len(scenario.actors)} actors, {len(scenario.subtasks)} subtask types, "
            f"{len(scenario.policies)} policies, {scenario.runs} runs{extra})",
            flush=True,
        )
    return status


def _schema(args: argparse.Namespace, out: Console, err: Console) -> int:
    print(json.dumps(json_schema(), indent=2))
    return 0


def _policies(args: argparse.Namespace, out: Console, err: Console) -> int:
    import inspect

    from policies import registry

    table = Table(title="registered policies")
    table.add_column("name")
    table.add_column("parameters (defaults)")
    table.add_column("description")
    for name, summary, params in registry.describe():
        shown = ", ".join(
            (p.name if p.default is inspect.Parameter.empty else f"{p.name}={p.default!r}")
            + (f" ({p.expected})" if p.kind != "any" else "")
            for p in params.values()
        )
        table.add_row(name, shown or "-", summary)
    out.print(table)
    return 0


def _analyze(args: argparse.Namespace, out: Console, err: Console) -> int:
    from analysis.contract import LEDGER_FILE
    from mission.study import StudyError, lock_folder

    result = args.result
    if not result.exists():
        _say(f"{result}: no such result folder")
        return EXIT_BAD_INPUT
    if not result.is_dir():
        _say(
            f"{result}: a file, not a result folder (analyze takes the folder a study "
            f"wrote, the one holding {LEDGER_FILE}: mission-sim analyze {result.parent})"
        )
        return EXIT_BAD_INPUT
    # it writes summary.csv and figures: not while a study writes this folder
    try:
        lock = lock_folder(result, study=False)
    except StudyError as exc:
        _say(str(exc))
        return EXIT_BAD_INPUT
    try:
        return _analyze_locked(args, result, out)
    finally:
        lock.release()


def _analyze_locked(args: argparse.Namespace, result: Path, out: Console) -> int:
    from analysis.checked import LedgerError
    from analysis.contract import LEDGER_NAMES, PARTS_DIR, SWEEP_FILE
    from analysis.load import is_sweep

    if not is_sweep(result) and not any((result / name).is_file() for name in LEDGER_NAMES):
        hint = (
            f"; its finished runs are under {PARTS_DIR}/ (the study did not finish: continue "
            f"it with --resume: mission-sim resume {shlex.quote(str(result))})"
            if (result / PARTS_DIR).is_dir()
            else ""
        )
        _say(f"{result}: no {', '.join(LEDGER_NAMES)} or {SWEEP_FILE}: not a result folder{hint}")
        return EXIT_BAD_INPUT
    try:
        _analyze_folder(result, out, figures=not args.no_figures, own=args.overwrite)
    except LedgerError as exc:
        _say(f"{exc}; nothing analysed (the ledger is refused, not repaired)")
        return EXIT_BAD_INPUT
    except (FileNotFoundError, ValueError) as exc:
        _say(f"{result}: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:
        name = f"{exc.filename}: " if exc.filename else ""
        _say(f"{result}: {name}{exc.strerror or exc}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        _say(
            f"{_stopped(exc)} during the analysis; the ledgers are untouched; "
            f"run it again with: mission-sim analyze {shlex.quote(str(result))}"
        )
        return _interrupt_code(exc)
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
