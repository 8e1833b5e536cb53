"""The process supervisor: executors, retries, crashed workers, signals, lost Dask workers.

When a worker process dies, every unfinished future of its pool fails, so the
culprit is unknown: in-progress markers (``IN_PROGRESS_DIR``) tell the runs that had
started from those that had not, and a run that crashed is retried alone.
"""

from __future__ import annotations

import concurrent.futures as cf
import dataclasses
import os
import shutil
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

from ledger.contract import IN_PROGRESS_DIR
from mission.study import pool_internals
from mission.study.errors import Terminated, WorkersGone
from mission.study.lock import drop_inherited_locks
from mission.study.plan import WorkItem, WorkPlan, WorkResult
from mission.study.report import StudyReport
from mission.study.worker import execute_marked

MAX_ATTEMPTS = 2  # a run is retried once, then reported as failed


#: seconds a study on a Dask cluster waits for a worker once every worker is gone
#: (a cluster being rescaled comes back within this; a dead one never does)
DASK_WORKER_WAIT = 60.0


def _interrupt(signum: int) -> KeyboardInterrupt:
    import signal

    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group; the parent alone decides what stops
    # (and workers would otherwise each print a KeyboardInterrupt traceback).
    # SIGTERM is how the parent stops a worker: a forked worker inherits the
    # parent's deferring handler, under which it would ignore it and run on.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    drop_inherited_locks()
    _die_with_parent()


def _die_with_parent() -> None:
    """On Linux, a worker is killed when the study's process dies, however it dies
    (SIGKILL included), instead of running on and writing parts into a folder that
    a resumed or forced study now owns. Best effort elsewhere."""
    import signal

    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        PR_SET_PDEATHSIG = 1
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    except (OSError, AttributeError):
        return
    if os.getppid() == 1:  # the parent died before the request took effect
        os._exit(1)


def _forks() -> bool:
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods()


def _local_executor(jobs: int, isolate: bool = False) -> cf.Executor:
    """In-process for one job; a process pool otherwise, or whenever ``isolate``
    (a run that may kill its process must not take the study with it)."""
    if jobs <= 1 and not isolate:
        return InlineExecutor()
    import multiprocessing as mp

    # forkserver/spawn would re-import everything per worker; fork is fast and safe here
    # because workers only run pure computations.
    method = "fork" if _forks() else None
    ctx = mp.get_context(method) if method else None
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_ignore_sigint)


class InlineExecutor(cf.Executor):
    """Runs items in the calling process when submitted: jobs=1, debuggers, tests."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except (KeyboardInterrupt, SystemExit):
            raise  # stop now, not after every other submitted item has run
        except BaseException as exc:  # noqa: BLE001 - handed to the caller via the future
            future.set_exception(exc)
        return future


class DeferredInterrupt:
    """Ctrl-C (or SIGTERM) while a process pool is up is noted and raised at the next
    safe point.

    A ``KeyboardInterrupt`` landing inside ``concurrent.futures`` (holding one of
    its locks, half-way through a submit) can leave the pool unable to shut down;
    raised from our own wait loop instead, the pool is stopped cleanly. Outside a
    pool (in-process runs) Ctrl-C interrupts at once, as usual. SIGTERM is raised as
    ``Terminated`` (a ``KeyboardInterrupt``), so that a study stopped by a batch
    system keeps its finished runs and stops its workers exactly as Ctrl-C does. A
    signal that the caller chose to ignore stays ignored.
    """

    def __init__(self) -> None:
        self.defer = False
        self.pending: int | None = None
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> DeferredInterrupt:
        import signal

        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                if signal.getsignal(signum) is not signal.SIG_IGN:
                    self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def _handler(self, signum: int, frame: Any) -> None:
        if self.defer:
            self.pending = signum
        else:
            raise _interrupt(signum)

    def check(self) -> None:
        if self.pending is not None:
            signum, self.pending = self.pending, None
            raise _interrupt(signum)

    def __exit__(self, *exc: object) -> None:
        import signal

        for signum, previous in self._previous.items():
            signal.signal(signum, previous)
        self._previous = {}


def quiet_signals(action: Callable[[], None]) -> None:
    """Run a short clean-up without a second Ctrl-C or SIGTERM interrupting it half-way."""
    import signal

    if threading.current_thread() is not threading.main_thread():
        action()
        return
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        action()
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def run_work_items(
    items: WorkPlan | list[WorkItem],
    executor: cf.Executor | None,
    jobs: int,
    report: StudyReport,
    interrupts: DeferredInterrupt | None = None,
) -> Iterator[WorkResult]:
    """Yield results as items finish, retrying each failed or crashed run once.

    When a worker process dies, every unfinished future of its pool fails, so the
    culprit is unknown. Runs that had started (a marker file says so) count an
    attempt and are retried alone in a one-worker pool, where a second crash names
    the run exactly; runs that had not started are resubmitted without penalty.
    A run that crashes a process is never retried in the study's own process.
    ``items`` are taken one at a time as workers free up (``WorkPlan``); only runs that
    failed or crashed are remembered, so memory does not grow with the study.
    """
    attempts: dict[tuple[str, int], int] = {}  # runs that failed or crashed, not all runs
    markers = report.out / IN_PROGRESS_DIR
    isolate = executor is None and jobs > 1
    fresh: WorkPlan | list[WorkItem] = items
    suspects: list[WorkItem] = []

    def failed(cell: str, run: int, error: str) -> WorkResult:
        return WorkResult(cell, run, None, 0, None, None, None, error=error)

    def tried(item: WorkItem) -> bool:
        return any(attempts.get((item.cell, r), 0) > 0 for r in item.runs)

    while len(fresh) or suspects:
        batches = ([fresh] if len(fresh) else []) + [[t] for t in suspects]
        queue: list[WorkItem] = []
        for batch in batches:
            width = jobs if batch is fresh else 1
            for item, results, exit_code in _run_batch(
                batch, executor, width, markers, isolate, interrupts
            ):
                if results is None:  # the worker process died
                    started = _marker(markers, item).exists()
                    _marker(markers, item).unlink(missing_ok=True)
                    if not started:
                        queue.append(item)
                        continue
                    for one in item.alone():  # retried one by one: a crash then names its run
                        key = (one.cell, one.run)
                        attempts[key] = attempts.get(key, 0) + 1
                        if len(item.runs) == 1:
                            report.crashes.append((one.cell, one.run, exit_code))
                        if attempts[key] < MAX_ATTEMPTS:
                            queue.append(one)
                            continue
                        code = f" (exit code {exit_code})" if exit_code is not None else ""
                        yield failed(
                            one.cell,
                            one.run,
                            f"the worker process running this run died{code}; "
                            f"tried {attempts[key]} times",
                        )
                    continue
                _marker(markers, item).unlink(missing_ok=True)
                for result in results:
                    key = (item.cell, result.run)
                    if result.error is not None and not result.storage:
                        attempts[key] = attempts.get(key, 0) + 1
                        if attempts[key] < MAX_ATTEMPTS:
                            queue.append(dataclasses.replace(item, runs=(result.run,)))
                            continue
                    yield result
        fresh = [t for t in queue if not tried(t)]
        suspects = [t for t in queue if tried(t)]
    shutil.rmtree(markers, ignore_errors=True)


def _marker(folder: Path, item: WorkItem) -> Path:
    return folder / f"{item.cell or '_'}-{item.run:06d}-{len(item.runs)}"


def _dead_exit_code(processes: dict) -> int | None:
    """The exit code of the worker that died (exact in a one-worker pool)."""
    import time

    codes = []
    for process in list(processes.values()):
        process.join(timeout=5)  # the pool may not have reaped it yet
        # The pool's own thread may reap the child between our waitpid and its
        # bookkeeping (our join then sees ECHILD and no code); its code lands on the
        # shared Process object a moment later.
        deadline = time.monotonic() + 2.0
        while process.exitcode is None and time.monotonic() < deadline:
            time.sleep(0.01)
        if process.exitcode is not None:
            codes.append(process.exitcode)
    # the pool SIGTERMs the survivors once one dies; the culprit is the other one
    culprits = [c for c in codes if c != -15]
    return (culprits or codes or [None])[0]


def _run_batch(
    batch: list[WorkItem],
    executor: cf.Executor | None,
    width: int,
    markers: Path,
    isolate: bool,
    interrupts: DeferredInterrupt | None = None,
) -> Iterator[tuple[WorkItem, list[WorkResult] | None, int | None]]:
    """(item, results, exit code) as each finishes; results None when its worker died.

    Work items are submitted a few at a time, so that results are committed as they
    arrive whatever the executor (the in-process one runs an item on submit) and an
    interrupted study has no backlog to cancel.
    """
    markers.mkdir(parents=True, exist_ok=True)
    interrupts = interrupts or DeferredInterrupt()
    interrupts.check()
    interrupts.defer = True  # from here until the pool is shut down
    children = pool_internals.PoolChildren()
    pool = executor or _local_executor(min(width, len(batch)), isolate)
    if isinstance(pool, InlineExecutor):
        interrupts.defer = False  # no pool internals to protect: stop mid-run
    window = max(2 * width, 64) if executor is not None else 2 * width
    if isinstance(pool, InlineExecutor):
        window = 1  # it runs an item on submit: submit the next only when asked
    todo = iter(batch)
    running: dict[cf.Future, WorkItem] = {}
    finished = False
    # the pool forgets its processes once broken; keep our own references
    processes = children.processes

    unsent: list[WorkItem] = []

    def refill() -> None:
        # the window is checked before an item is taken: taken after, each wait that
        # timed out with the window full submitted one more, and a study whose items
        # finish slowly had all of them in the pool (a stopped cell's too: stop:)
        while len(running) < window:
            item = next(todo, None)
            if item is None:
                return
            marker = str(_marker(markers, item)) if executor is None else None
            try:
                running[pool.submit(execute_marked, item, marker)] = item
                children.update()
            except (BrokenProcessPool, RuntimeError):
                # a worker died: this pool takes no more work; the caller resubmits
                unsent.append(item)
                unsent.extend(todo)
                return

    watch = _WorkerWatch(executor)
    try:
        refill()
        while running:
            done, _ = cf.wait(running, timeout=0.1, return_when=cf.FIRST_COMPLETED)
            interrupts.check()
            watch.check(bool(done))
            for future in done:
                item = running.pop(future)
                try:
                    yield item, future.result(), None
                except BrokenProcessPool:
                    yield item, None, _dead_exit_code(processes)
                except Exception as exc:  # the executor itself failed this item
                    failures = [
                        WorkResult(item.cell, r, None, 0, None, None, None, error=repr(exc))
                        for r in item.runs
                    ]
                    yield item, failures, None
            refill()
        for item in unsent:
            yield item, None, None  # never started: resubmitted without counting an attempt
        finished = True
    finally:
        if executor is None:
            if not finished:
                _stop_workers(pool, children)
            pool.shutdown(wait=True, cancel_futures=True)
        else:
            for future in running:
                future.cancel()
        interrupts.defer = False


class _WorkerWatch:
    """Stops a study whose cluster has had no worker for DASK_WORKER_WAIT seconds.

    A Dask scheduler keeps the tasks of dead workers waiting for new ones, forever;
    a local pool instead fails its futures when a worker dies, so only executors with
    a Dask client are watched. Probed at most once a second, and only while no item
    finishes: a study that makes progress pays nothing.
    """

    def __init__(self, executor: cf.Executor | None) -> None:
        self.client = pool_internals.dask_client(executor)
        self.workers: Callable[[], Any] | None = getattr(self.client, "nthreads", None)
        self.next_probe = time.monotonic() + 1.0
        self.gone_since: float | None = None

    def check(self, progressed: bool) -> None:
        if self.workers is None:
            return
        now = time.monotonic()
        if progressed:
            self.gone_since = None
            return
        if now < self.next_probe:
            return
        self.next_probe = now + 1.0
        if getattr(self.client, "status", None) == "closed":
            # the client gave up reconnecting: its tasks are gone with the connection
            raise WorkersGone(
                "the connection to the Dask scheduler is lost (it could not be re-established); "
                "the study stopped"
            )
        try:
            alive = len(self.workers())
        except Exception:  # the scheduler itself is unreachable: no worker either
            alive = 0
        if alive:
            self.gone_since = None
        elif self.gone_since is None:
            self.gone_since = now
        elif now - self.gone_since >= DASK_WORKER_WAIT:
            raise WorkersGone(
                f"every worker of the Dask cluster is gone (none for {DASK_WORKER_WAIT:.0f} s); "
                "the study stopped"
            )


def _stop_workers(pool: cf.Executor, children: pool_internals.PoolChildren) -> None:
    """Interrupted: stop runs in progress now (they would not be kept anyway)."""
    workers = children.update()
    for process in workers.values():
        if process.exitcode is None:
            process.terminate()
    for process in workers.values():
        process.join(timeout=10)
    pool_internals.unblock_result_reader(pool)
