"""Monte Carlo studies and sweeps: tasks, executors, streaming to disk, resume.

A *task* is plain data (a resolved scenario mapping, a cell name and a run index),
never a SimPy object, so any ``concurrent.futures.Executor`` can run it: the
in-process one for ``jobs=1``, a process pool, or a Dask cluster's executor. Each
finished run is formatted to CSV by its worker and committed to disk by the parent
as it arrives (``<out>/<cell>/.parts/run-NNNNNN.csv``); when every run of a cell is
in, the parts are joined in run order into the cell's ledger, atomically. The
ledger therefore does not depend on the number of workers or on the order in which
runs finish, an interrupted study resumes from its parts, and memory stays at a few
runs whatever the study size.
"""

from __future__ import annotations

import concurrent.futures as cf
import json
import os
import shutil
import traceback
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission import ledger
from mission.actors import LOCATIONS
from mission.scenario import Cell, Scenario, expand_sweep

MANIFEST = "study.json"
PARTS = ".parts"
MAX_ATTEMPTS = 2  # a run is retried once, then reported as failed


class StudyError(RuntimeError):
    """The study cannot start (output folder conflicts, changed scenario on resume)."""


@dataclass(frozen=True, slots=True)
class Task:
    """One run of one cell, as plain picklable data."""

    cell: str
    run: int
    scenario: dict[str, Any]
    fingerprint: str


@dataclass(frozen=True, slots=True)
class TaskResult:
    cell: str
    run: int
    seed: int | None
    rows: int
    csv: str | None
    header: str | None
    trace_csv: str | None
    error: str | None = None


_MODEL_CACHE: dict[str, Any] = {}


def execute(task: Task) -> TaskResult:
    """Run one task (in whatever process the executor chose) and format its rows."""
    from mission.run import Model, run_engine

    try:
        entry = _MODEL_CACHE.get(task.fingerprint)
        if entry is None:
            scenario = Scenario.model_validate(task.scenario)
            entry = (scenario, Model(scenario))
            _MODEL_CACHE.clear()  # one scenario at a time is enough; keeps memory flat
            _MODEL_CACHE[task.fingerprint] = entry
        scenario, model = entry
        result = run_engine(scenario, task.run, model)
        trace_csv = None
        if result.trace is not None:
            trace = ledger.trace_frame(
                result.trace,
                scenario.actor_names,
                tuple(a.kind for a in scenario.actors),
                LOCATIONS,
            )
            trace_csv = trace.to_csv(
                index=False, float_format=ledger.FLOAT_FORMAT, lineterminator="\n"
            )
        return TaskResult(
            task.cell,
            task.run,
            result.seed,
            result.n_rows,
            ledger.format_rows(result.columns),
            ledger.header_line(result.columns),
            trace_csv,
        )
    except Exception as exc:  # a failed run is recorded, not fatal to the batch
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        return TaskResult(task.cell, task.run, None, 0, None, None, None, error=detail)


# ----------------------------------------------------------------------------------------
# output folders


@dataclass
class CellOutput:
    """One cell's folder: manifest, parts, ledger."""

    cell: Cell
    folder: Path
    compress: bool

    @property
    def parts(self) -> Path:
        return self.folder / PARTS

    @property
    def ledger_path(self) -> Path:
        return self.folder / ("ledger.csv.gz" if self.compress else "ledger.csv")

    def part(self, run: int) -> Path:
        return self.parts / f"run-{run:06d}.csv"

    def done_runs(self) -> set[int]:
        if not self.parts.exists():
            return set()
        return {int(p.stem.split("-")[1]) for p in self.parts.glob("run-*.csv")}


@dataclass
class StudyReport:
    """What happened: folders written, runs done, failures."""

    out: Path
    cells: list[CellOutput]
    runs_total: int
    runs_done: int = 0
    runs_resumed: int = 0
    failures: list[tuple[str, int, str]] = field(default_factory=list)
    interrupted: bool = False

    @property
    def ok(self) -> bool:
        return not self.failures and not self.interrupted


def finished_runs(scenario: Scenario, out: Path) -> int:
    """How many runs of the study in ``out`` are on disk (parts or a whole ledger)."""
    total = 0
    for cell in expand_sweep(scenario):
        c = CellOutput(cell, out / cell.name if cell.name else out, scenario.output.compress)
        total += cell.scenario.runs if c.ledger_path.exists() else len(c.done_runs())
    return total


def _manifest(scenario: Scenario) -> dict[str, Any]:
    return {"scenario": scenario.name, "fingerprint": scenario.fingerprint(), "runs": scenario.runs}


def prepare_output(scenario: Scenario, out: Path, resume: bool, force: bool) -> None:
    """Check the output folder: refuse to mix studies, clear it for a fresh start."""
    manifest_path = out / MANIFEST
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: exists and is not a folder")
    existing = None
    if manifest_path.exists():
        try:
            existing = json.loads(manifest_path.read_text())
        except (OSError, ValueError):
            existing = {}
    non_empty = out.exists() and any(out.iterdir())
    mine = _manifest(scenario)
    if resume:
        if existing is None:
            raise StudyError(f"{out}: nothing to resume (no {MANIFEST} in this folder)")
        if existing.get("fingerprint") != mine["fingerprint"]:
            raise StudyError(
                f"{out}: cannot resume: the scenario or its seed changed since this study was started "
                "(use a new --out, or --force to start over)"
            )
        return
    foreign = existing is None or existing.get("fingerprint") != mine["fingerprint"]
    if non_empty and not force and foreign:
        raise StudyError(
            f"{out}: folder is not empty and holds another study's results "
            "(choose another --out, or pass --force to overwrite)"
        )
    if non_empty:
        for child in out.iterdir():
            if child.is_dir():
                shutil.rmtree(child)
            else:
                child.unlink()
    out.mkdir(parents=True, exist_ok=True)
    ledger.atomic_write(manifest_path, json.dumps(mine, indent=2) + "\n")


def _write_cell_metadata(c: CellOutput) -> None:
    c.folder.mkdir(parents=True, exist_ok=True)
    ledger.atomic_write(c.folder / "scenario.resolved.yaml", c.cell.scenario.resolved_yaml())


def _write_sweep_index(out: Path, cells: list[CellOutput]) -> None:
    import pandas as pd

    rows = []
    for c in cells:
        s = c.cell.scenario
        rows.append(
            {
                "cell": c.cell.name,
                **{
                    k: (json.dumps(v) if isinstance(v, list | dict) else v)
                    for k, v in c.cell.values.items()
                },
                "n_actors": len(s.actors),
                "n_crew": sum(a.kind == "crew" for a in s.actors),
                "n_ground": sum(a.kind == "ground" for a in s.actors),
                "n_subtasks": len(s.subtasks),
            }
        )
    ledger.atomic_write(
        out / "sweep.csv", pd.DataFrame(rows).to_csv(index=False, lineterminator="\n")
    )


# ----------------------------------------------------------------------------------------
# running


def _local_executor(jobs: int) -> cf.Executor:
    if jobs <= 1:
        return InlineExecutor()
    import multiprocessing as mp

    # forkserver/spawn would re-import everything per worker; fork is fast and safe here
    # because workers only run pure computations.
    method = "fork" if "fork" in mp.get_all_start_methods() else None
    ctx = mp.get_context(method) if method else None
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx)


class InlineExecutor(cf.Executor):
    """Runs tasks in the calling process when submitted: jobs=1, debuggers, tests."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - handed to the caller via the future
            future.set_exception(exc)
        return future


def run_study(
    scenario: Scenario,
    out: Path,
    jobs: int | None = None,
    executor: cf.Executor | None = None,
    resume: bool = False,
    force: bool = False,
    on_progress: Callable[[int, int], None] | None = None,
) -> StudyReport:
    """Run every run of every cell, streaming results to ``out``.

    ``executor`` (any ``concurrent.futures.Executor``) overrides ``jobs``; the
    default is a process pool with one worker per core (``jobs``).
    """
    out = Path(out)
    prepare_output(scenario, out, resume, force)
    cells = expand_sweep(scenario)
    compress = scenario.output.compress
    outputs = [CellOutput(c, out / c.name if c.name else out, compress) for c in cells]
    ledger.atomic_write(out / "scenario.resolved.yaml", _top_resolved(scenario))
    for c in outputs:
        _write_cell_metadata(c)
    if scenario.sweep is not None:
        _write_sweep_index(out, outputs)

    pending: list[Task] = []
    report = StudyReport(out, outputs, runs_total=sum(c.cell.scenario.runs for c in outputs))
    for c in outputs:
        done = c.done_runs() if resume else set()
        report.runs_resumed += len(done)
        if not resume and c.parts.exists():
            shutil.rmtree(c.parts)
        data = c.cell.scenario.model_dump(mode="json")
        fp = c.cell.scenario.fingerprint()
        pending.extend(
            Task(c.cell.name, r, data, fp) for r in range(c.cell.scenario.runs) if r not in done
        )
    report.runs_done = report.runs_resumed
    if on_progress:
        on_progress(report.runs_done, report.runs_total)
    by_name = {c.cell.name: c for c in outputs}

    jobs = jobs or os.cpu_count() or 1
    try:
        for result in _run_tasks(pending, executor, jobs, report):
            c = by_name[result.cell]
            if result.error is not None:
                report.failures.append((result.cell, result.run, result.error))
                continue
            c.parts.mkdir(parents=True, exist_ok=True)
            if result.run == 0 or not (c.parts / "header.csv").exists():
                ledger.atomic_write(c.parts / "header.csv", result.header or "")
            if result.trace_csv is not None:
                ledger.atomic_write(c.folder / "trace.csv", result.trace_csv)
            ledger.atomic_write(c.part(result.run), result.csv or "")
            report.runs_done += 1
            if on_progress:
                on_progress(report.runs_done, report.runs_total)
    except KeyboardInterrupt:
        report.interrupted = True
        raise
    finally:
        _finish(outputs, report)
    return report


def _top_resolved(scenario: Scenario) -> str:
    if scenario.sweep is None:
        return scenario.resolved_yaml()
    import yaml

    return yaml.safe_dump(scenario._source, sort_keys=False)


def _finish(outputs: list[CellOutput], report: StudyReport) -> None:
    """Join each complete cell's parts into its ledger; record failures."""
    failed = {(cell, run) for cell, run, _ in report.failures}
    for c in outputs:
        runs = c.cell.scenario.runs
        done = c.done_runs()
        missing = [r for r in range(runs) if r not in done]
        if report.interrupted or any((c.cell.name, r) not in failed for r in missing):
            continue  # incomplete: keep the parts for --resume
        header_path = c.parts / "header.csv"
        if not done or not header_path.exists():
            continue
        header = header_path.read_text()
        ledger.concatenate(c.ledger_path, header, [c.part(r) for r in sorted(done)], c.compress)
        if missing:
            ledger.atomic_write(
                c.folder / "failed_runs.csv",
                "run,error\n"
                + "".join(
                    f"{run},{json.dumps(err)}\n"
                    for cell, run, err in report.failures
                    if cell == c.cell.name
                ),
            )
        else:
            shutil.rmtree(c.parts, ignore_errors=True)
            (c.folder / "failed_runs.csv").unlink(missing_ok=True)


def _run_tasks(
    tasks: list[Task], executor: cf.Executor | None, jobs: int, report: StudyReport
) -> Iterator[TaskResult]:
    """Yield results as tasks finish, retrying each failed or crashed run once.

    When a worker process dies, every unfinished future of its pool fails, so the
    culprit is unknown. Runs that had started (a marker file says so) count an
    attempt and are retried alone in a one-worker pool, where a second crash names
    the run exactly; runs that had not started are resubmitted without penalty.
    """
    attempts = {(t.cell, t.run): 0 for t in tasks}
    markers = report.out / ".running"
    queue = list(tasks)
    while queue:
        fresh = [t for t in queue if attempts[(t.cell, t.run)] == 0]
        suspects = [t for t in queue if attempts[(t.cell, t.run)] > 0]
        queue = []
        batches = ([fresh] if fresh else []) + [[t] for t in suspects]
        for batch in batches:
            width = jobs if batch is fresh else 1
            for task, result in _run_batch(batch, executor, width, markers):
                key = (task.cell, task.run)
                if result is None or result.error is not None:
                    started = result is not None or _marker(markers, task).exists()
                    _marker(markers, task).unlink(missing_ok=True)
                    if not started:
                        queue.append(task)
                        continue
                    attempts[key] += 1
                    if attempts[key] < MAX_ATTEMPTS:
                        queue.append(task)
                        continue
                    if result is None:
                        result = TaskResult(
                            task.cell,
                            task.run,
                            None,
                            0,
                            None,
                            None,
                            None,
                            error="the worker process running this run died",
                        )
                yield result
    shutil.rmtree(markers, ignore_errors=True)


def _marker(folder: Path, task: Task) -> Path:
    return folder / f"{task.cell or '_'}-{task.run:06d}"


def _run_batch(
    batch: list[Task], executor: cf.Executor | None, width: int, markers: Path
) -> Iterator[tuple[Task, TaskResult | None]]:
    """(task, result) as each finishes; result None when its worker process died."""
    markers.mkdir(parents=True, exist_ok=True)
    pool = executor or _local_executor(min(width, len(batch)))
    try:
        futures = {
            pool.submit(
                execute_marked, t, str(_marker(markers, t)) if executor is None else None
            ): t
            for t in batch
        }
        for future in cf.as_completed(futures):
            task = futures[future]
            try:
                yield task, future.result()
            except cf.process.BrokenProcessPool:
                yield task, None
            except Exception as exc:  # the executor itself failed this task
                yield (
                    task,
                    TaskResult(task.cell, task.run, None, 0, None, None, None, error=repr(exc)),
                )
    finally:
        if executor is None:
            pool.shutdown(wait=True, cancel_futures=True)


def execute_marked(task: Task, marker: str | None) -> TaskResult:
    """``execute`` with a marker file present while the run is in progress."""
    if marker is None:
        return execute(task)
    Path(marker).touch()
    result = execute(task)
    Path(marker).unlink(missing_ok=True)
    return result
