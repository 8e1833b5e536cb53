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

import collections
import concurrent.futures as cf
import dataclasses
import errno
import functools
import hashlib
import itertools
import json
import os
import shutil
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mission import ledger
from mission.actors import LOCATIONS
from mission.config import Cell, Scenario, expand_sweep

MANIFEST = "study.json"
PARTS = ".parts"
MARKERS = ".running"
FAILED = "failed_runs.csv"
LOCK = ".lock"
#: what the joined ledger holds (runs, rows, bytes, digest), written after the ledger:
#: a ledger counts as complete only when it matches its record
LEDGER_RECORD = "ledger.record.json"
MAX_ATTEMPTS = 2  # a run is retried once, then reported as failed
#: a disk that refuses writes: retrying a run, or running more, cannot help
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})
#: seconds a study on a Dask cluster waits for a worker once every worker is gone
#: (a cluster being rescaled comes back within this; a dead one never does)
DASK_WORKER_WAIT = 60.0


class StudyError(RuntimeError):
    """The study cannot start (output folder conflicts, changed scenario on resume)."""


class StudyIncomplete(RuntimeError):
    """The study stopped, or ended, without ledgers that match its manifest (exit 1).

    Raised by ``run_study`` when the disk refuses a part (the runs committed so far
    are kept) and by ``StudyReport.check`` when a ledger is missing or does not match
    its record. The message says what is missing; ``--resume`` continues the study.
    """


class WorkersGone(RuntimeError):
    """Every worker of the study's cluster is gone: the study stops, its finished runs kept."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled exactly as Ctrl-C is (workers stopped, finished runs kept);
    a subclass so that the command can exit with 143 instead of 130."""


def _interrupt(signum: int) -> KeyboardInterrupt:
    import signal

    return Terminated() if signum == signal.SIGTERM else KeyboardInterrupt()


#: most runs one task steps in lockstep (study mode, ``mission.block``): wider blocks
#: amortise numpy's per-call cost over more runs (measured here: 0.23 s per run of the
#: baseline with 8 lanes, 0.08 s with 32, 0.05 s with 96)
MAX_BLOCK = 128
#: bytes a block's stacked tapes may take per worker (about 90 bytes per request and actor)
BLOCK_BYTES = 150 * 2**20
TAPE_BYTES_PER_EVENT_ACTOR = 90
#: most bytes of ledger columns a study hands back in memory (``run_study(keep=...)``);
#: the 500-run baseline's eight digest columns take about 210 MiB, and the analysis
#: peaks near 750 MiB with them (the 1 GiB budget leaves room for about 550 runs)
KEEP_BYTES = 256 * 2**20


@dataclass(frozen=True, slots=True)
class Task:
    """A block of runs of one cell, as plain picklable data."""

    cell: str
    runs: tuple[int, ...]
    scenario: dict[str, Any]
    fingerprint: str
    #: the cell's output folder when the worker shares the study's disk (local
    #: processes): the worker then commits each run's part itself, so a block's
    #: text never crosses processes nor sits in memory all at once
    folder: str | None = None
    #: ledger columns the worker also returns as values (``ledger.read_back``)
    keep: tuple[str, ...] = ()

    @property
    def run(self) -> int:
        return self.runs[0]

    def alone(self) -> list[Task]:
        """One task per run (a failed block's runs are retried one by one)."""
        return [dataclasses.replace(self, runs=(r,)) for r in self.runs]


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
    written: bool = False  # the worker committed the part itself (Task.folder)
    #: the Task's ``keep`` columns, as read back from this run's ledger text
    kept: dict[str, Any] | None = None
    #: the committed part's file name, which carries its record (``part_name``)
    part: str | None = None
    #: the error was the disk refusing a write (STORAGE_ERRNOS): the study stops
    storage: bool = False


_MODEL_CACHE: dict[str, Any] = {}


def execute(task: Task) -> list[TaskResult]:
    """Run one task (in whatever process the executor chose) and format its rows."""
    from mission.engine.lockstep import run_block
    from mission.engine.model import RequestModel as Model
    from mission.engine.runner import run_engine

    try:
        entry = _MODEL_CACHE.get(task.fingerprint)
        if entry is None:
            scenario = Scenario.model_validate(task.scenario)
            entry = (scenario, Model(scenario))
            _MODEL_CACHE.clear()  # one scenario at a time is enough; keeps memory flat
            _MODEL_CACHE[task.fingerprint] = entry
        scenario, model = entry
        if scenario.failures.mode == "periodic":
            results = run_block(scenario, list(task.runs), model)
        else:
            results = [run_engine(scenario, r, model) for r in task.runs]
        if task.folder is None:
            return [_formatted(task.cell, scenario, r, task.keep) for r in results]
        return _format_and_commit(task, scenario, results)
    except Exception as exc:  # a failed run is recorded, not fatal to the batch
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        storage = isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS
        return [
            TaskResult(task.cell, r, None, 0, None, None, None, error=detail, storage=storage)
            for r in task.runs
        ]


def _format_and_commit(task: Task, scenario: Scenario, results: list) -> list[TaskResult]:
    """Format each run and commit its part, in run order.

    A part's write and fsync wait on the disk without holding the GIL, so one
    writer thread commits a run while the next is formatted (at most two parts wait).
    """
    folder = Path(task.folder)
    out: list[TaskResult] = []
    with cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="mission-sim-commit") as writer:
        waiting: collections.deque[cf.Future] = collections.deque()
        for result in results:
            formatted = _formatted(task.cell, scenario, result, task.keep)
            waiting.append(writer.submit(commit_part, folder, formatted, task.fingerprint))
            if len(waiting) > 2:
                out.append(waiting.popleft().result())
        out.extend(future.result() for future in waiting)
    return out


def _formatted(cell: str, scenario: Scenario, result, keep: tuple[str, ...] = ()) -> TaskResult:
    trace_csv = None
    if result.trace is not None:
        trace = ledger.trace_frame(
            result.trace,
            scenario.actor_names,
            tuple(a.kind for a in scenario.actors),
            LOCATIONS,
        )
        trace_csv = trace.to_csv(index=False, float_format=ledger.FLOAT_FORMAT, lineterminator="\n")
    kept = None
    if keep:
        csv, kept = ledger.format_and_read_back(result.columns, keep)
    else:
        csv = ledger.format_rows(result.columns)
    return TaskResult(
        cell,
        result.run,
        result.seed,
        result.n_rows,
        csv,
        ledger.header_line(result.columns),
        trace_csv,
        kept=kept,
    )


HEADER = "header.csv"


def _part_hash(fingerprint: str, cell: str, run: int, header: bytes) -> Any:
    # sha256 (truncated to 128 bits in the name): with the CPU's SHA instructions it
    # hashes a 2.4 MB part in about 2 ms, faster here than blake2b
    h = hashlib.sha256(f"mission-sim part\0{fingerprint}\0{cell}\0{run}\0".encode())
    h.update(header)
    h.update(b"\0")
    return h


def part_digest(fingerprint: str, cell: str, run: int, header: bytes, data: bytes) -> str:
    """The checksum of one run's part: its bytes, the header they are joined under,
    and which study, cell and run they belong to (a part copied over another run's,
    or from another study's folder, does not verify)."""
    h = _part_hash(fingerprint, cell, run, header)
    h.update(data)
    return h.hexdigest()[:32]


def part_name(run: int, rows: int, digest: str) -> str:
    """A part's file name carries its record (run, rows, checksum): the one rename that
    commits the part commits its record with it, so neither exists without the other."""
    return f"run-{run:06d}-{rows}-{digest}.csv"


def parse_part_name(name: str) -> tuple[int, int, str] | None:
    """(run, rows, digest) from ``part_name``; None for any other name."""
    if not (name.startswith("run-") and name.endswith(".csv")):
        return None
    fields = name[4:-4].split("-")
    if len(fields) != 3 or not (fields[0].isdigit() and fields[1].isdigit()):
        return None
    if len(fields[2]) != 32 or any(ch not in "0123456789abcdef" for ch in fields[2]):
        return None
    return int(fields[0]), int(fields[1]), fields[2]


def commit_part(folder: Path, result: TaskResult, fingerprint: str) -> TaskResult:
    """Write one finished run's part (and header, trace) atomically; drop its text.

    The checksum is taken once, of the bytes about to be written; the row count is
    the run's (one line per row), not counted again.
    """
    parts = folder / PARTS
    parts.mkdir(parents=True, exist_ok=True)
    header = (result.header or "").encode()
    if not (parts / HEADER).exists():
        ledger.atomic_write(parts / HEADER, header)
    if result.trace_csv is not None:
        ledger.atomic_write(folder / "trace.csv", result.trace_csv)
    data = (result.csv or "").encode()
    digest = part_digest(fingerprint, result.cell, result.run, header, data)
    name = part_name(result.run, result.rows, digest)
    ledger.atomic_write(parts / name, data)
    return dataclasses.replace(
        result, csv=None, header=None, trace_csv=None, written=True, part=name
    )


def _block_size(count: int, jobs: int, lockstep: bool, events_x_actors: int) -> int:
    if not lockstep:
        return 1
    by_memory = BLOCK_BYTES // max(events_x_actors * TAPE_BYTES_PER_EVENT_ACTOR, 1)
    return max(1, min(MAX_BLOCK, by_memory, -(-count // (2 * max(jobs, 1)))))


def blocks(
    runs: Iterable[int],
    jobs: int,
    lockstep: bool,
    events_x_actors: int = 0,
    count: int | None = None,
) -> Iterator[tuple[int, ...]]:
    """Split runs into tasks: blocks of up to MAX_BLOCK runs, at least two per worker.

    A block's tapes must also fit in BLOCK_BYTES (``events_x_actors`` is one run's
    requests times actors). Blocking changes no result (a run's rows do not depend
    on its block), only how work is shared out and how often finished runs reach
    the disk. Blocks are made as they are asked for, so memory does not grow with
    the number of runs; ``count`` is how many ``runs`` yields (default ``len(runs)``).
    """
    if count is None:
        count = len(runs)  # type: ignore[arg-type]
    size = _block_size(count, jobs, lockstep, events_x_actors)
    todo = iter(runs)
    while block := tuple(itertools.islice(todo, size)):
        yield block


def _count_blocks(count: int, jobs: int, lockstep: bool, events_x_actors: int) -> int:
    return -(-count // _block_size(count, jobs, lockstep, events_x_actors))


class _Plan:
    """The study's tasks, made one at a time as the executor asks for them.

    Sized (the pool's width depends on how many tasks there are), but never a list:
    planning a billion runs takes the memory of planning ten.
    """

    def __init__(self) -> None:
        self._cells: list[Callable[[], Iterator[Task]]] = []
        self._len = 0

    def add(self, tasks: Callable[[], Iterator[Task]], count: int) -> None:
        if count:
            self._cells.append(tasks)
            self._len += count

    def __len__(self) -> int:
        return self._len

    def __iter__(self) -> Iterator[Task]:
        return itertools.chain.from_iterable(make() for make in self._cells)


# ----------------------------------------------------------------------------------------
# output folders


@dataclass
class CellOutput:
    """One cell's folder: manifest, parts, ledger."""

    cell: Cell
    folder: Path
    compress: bool
    #: run -> file name of its part, for parts known good in this invocation (committed
    #: now, or kept and verified on resume): the only parts ever joined
    verified: dict[int, str] = field(default_factory=dict, repr=False)

    @property
    def parts(self) -> Path:
        return self.folder / PARTS

    @property
    def ledger_path(self) -> Path:
        return self.folder / ("ledger.csv.gz" if self.compress else "ledger.csv")

    @property
    def record_path(self) -> Path:
        return self.folder / LEDGER_RECORD

    @functools.cached_property
    def fingerprint(self) -> str:
        return self.cell.scenario.fingerprint()

    def _part_files(self) -> Iterator[Path]:
        if self.parts.exists():
            yield from self.parts.glob("run-*.csv")

    def done_runs(self) -> set[int]:
        """Runs with a part on disk (not yet verified: see ``verify_kept``)."""
        return {
            parsed[0]
            for parsed in (parse_part_name(p.name) for p in self._part_files())
            if parsed is not None
        }

    def verify_kept(self) -> list[tuple[int, str]]:
        """Check every kept part against its record; remove those that fail.

        Returns (run, why) for each part removed; the runs that passed are in
        ``verified``. Each part is read once, a block at a time.
        """
        runs = self.cell.scenario.runs
        header_path = self.parts / HEADER
        header = header_path.read_bytes() if header_path.exists() else None
        rejected: list[tuple[int, str]] = []
        for path in sorted(self._part_files()):
            parsed = parse_part_name(path.name)
            if parsed is None:
                head = path.name[4:-4].split("-")[0].split(".")[0]
                run = int(head) if head.isdigit() else -1
                why = f"{path.name}: no record of its rows and checksum"
            else:
                run, rows, digest = parsed
                why = self._check_part(path, run, rows, digest, header)
                if why is None and run in self.verified:
                    why = "a second part for this run"
                if why is None and run >= runs:
                    why = f"not a run of this study (it has {runs})"
            if why is None:
                self.verified[run] = path.name
                continue
            path.unlink(missing_ok=True)
            rejected.append((run, why))
        if header is not None and not self.verified:
            # no part vouches for the header: write it afresh with the next part
            header_path.unlink(missing_ok=True)
        return sorted(rejected)

    def _check_part(
        self, path: Path, run: int, rows: int, digest: str, header: bytes | None
    ) -> str | None:
        """Why the part at ``path`` does not match its record, or None when it does."""
        if header is None:
            return f"{HEADER} is missing"
        h = _part_hash(self.fingerprint, self.cell.name, run, header)
        lines = 0
        first = b""
        with open(path, "rb") as fh:
            while chunk := fh.read(1 << 20):
                if not first:
                    first = chunk[:32]
                h.update(chunk)
                lines += chunk.count(b"\n")
        if h.hexdigest()[:32] == digest:
            return None
        if lines != rows:
            return f"{lines} rows, expected {rows}"
        owner = first.split(b",", 1)[0]
        if owner.isdigit() and int(owner) != run:
            return f"holds the rows of run {int(owner)}"
        return "checksum mismatch"

    def ledger_problem(self, failed: frozenset[int] = frozenset()) -> str | None:
        """Why this cell's ledger does not match its manifest (every run but ``failed``,
        joined in run order, as its record says), or None when it does."""
        name = self.ledger_path.name
        where = f"{self.cell.name}/{name}" if self.cell.name else name
        if not self.ledger_path.exists():
            return f"{where} is missing"
        try:
            record = json.loads(self.record_path.read_text())
            joined, missing, size = record["joined"], record["missing"], record["bytes"]
        except (OSError, ValueError, KeyError, TypeError):
            return f"{where} has no valid record ({LEDGER_RECORD}) of the runs it holds"
        runs = self.cell.scenario.runs
        actual = self.ledger_path.stat().st_size
        if actual != size:
            return f"{where} is {actual} bytes, its record says {size}"
        if record.get("runs") != runs or joined + len(missing) != runs:
            return f"{where} holds {joined} run(s) of {record.get('runs')}, expected {runs}"
        if set(missing) != set(failed):
            lacking = sorted(set(missing) - set(failed))
            return (
                f"{where} lacks run(s) {_runs_text(lacking)}"
                if lacking
                else (f"{where} holds run(s) its record lists as failed")
            )
        if not missing and (self.folder / FAILED).exists():
            return f"{where} is whole but {FAILED} is still beside it"
        return None

    @property
    def complete(self) -> bool:
        """The ledger holds every run and matches its record: the record is written
        after the ledger, and a failure list is removed only once a full ledger
        replaced the partial one."""
        return self.ledger_problem() is None


def _runs_text(runs: list[int], most: int = 10) -> str:
    shown = ", ".join(map(str, runs[:most]))
    return shown + (f" and {len(runs) - most} more" if len(runs) > most else "")


@dataclass
class StudyReport:
    """What happened: folders written, runs done, failures."""

    out: Path
    cells: list[CellOutput]
    runs_total: int
    runs_done: int = 0
    runs_resumed: int = 0
    failures: list[tuple[str, int, str]] = field(default_factory=list)
    #: (cell, run, exit code) each time a worker process died running a run
    crashes: list[tuple[str, int, int | None]] = field(default_factory=list)
    interrupted: bool = False
    #: (cell, run, why) for each kept part that failed verification on resume (rerun)
    rejected: list[tuple[str, int, str]] = field(default_factory=list)
    #: (cell, error) for each ledger that could not be written (its parts are kept)
    unwritten: list[tuple[str, str]] = field(default_factory=list)
    #: why the study stopped early, when the disk refused a part (``StudyIncomplete``)
    disk_error: str | None = None
    #: cell -> the columns ``run_study(keep=...)`` asked for (see ``take_kept``)
    kept: dict[str, ledger.ColumnStore] = field(default_factory=dict, repr=False)
    _finisher: _Finisher | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return not self.failures and not self.interrupted and not self.unwritten

    def check(self) -> None:
        """Raise StudyIncomplete unless every cell's ledger matches its manifest.

        Waits for the ledgers first (``wait``). A cell whose runs all failed has no
        ledger to check (its failures are reported as such).
        """
        self.wait()
        problems = []
        unwritten = dict(self.unwritten)
        for c in self.cells:
            failed = frozenset(r for cell, r, _ in self.failures if cell == c.cell.name)
            if len(failed) >= c.cell.scenario.runs:
                continue
            label = f"{c.cell.name}/{c.ledger_path.name}" if c.cell.name else c.ledger_path.name
            if c.cell.name in unwritten:
                problems.append(
                    f"{label} could not be written ({unwritten[c.cell.name]}); "
                    f"its {len(c.verified)} committed run(s) are kept in {c.parts}"
                )
                continue
            problem = c.ledger_problem(failed)
            if problem is not None:
                problems.append(problem)
        if problems:
            raise StudyIncomplete(f"{self.out}: the study is incomplete: " + "; ".join(problems))

    def wait(self) -> None:
        """Until the ledgers are written (``run_study(background=True)``); re-raises its error."""
        finisher = self._finisher
        if finisher is not None:
            self._finisher = None
            finisher.join()

    def take_kept(self, cell: str = "") -> dict[str, Any] | None:
        """The kept columns of every run of ``cell``, in ledger order, handed over.

        None when any run is missing: runs resumed from an earlier invocation,
        failed runs, or columns that would pass KEEP_BYTES. Read the ledger then.
        """
        store = self.kept.pop(cell, None)
        total = next((c.cell.scenario.runs for c in self.cells if c.cell.name == cell), None)
        return None if store is None or total is None else store.columns(total)


def finished_runs(scenario: Scenario, out: Path) -> int:
    """How many runs of the study in ``out`` are on disk (parts or a whole ledger)."""
    total = 0
    for cell in expand_sweep(scenario):
        c = CellOutput(cell, out / cell.name if cell.name else out, scenario.output.compress)
        total += cell.scenario.runs if c.complete else len(c.done_runs())
    return total


class FolderLock:
    """This process's exclusive hold on a results folder (``lock_folder``)."""

    def __init__(self, key: str, fd: int | None) -> None:
        self.key = key
        self.fd = fd
        self.count = 1

    def release(self) -> None:
        with _LOCKS_GUARD:
            self.count -= 1
            if self.count > 0:
                return
            _LOCKS.pop(self.key, None)
            if self.fd is not None:
                os.close(self.fd)  # the OS drops the flock with the last descriptor
                self.fd = None


#: folders this process holds, by real path: the command holds its folder across the
#: study and its analysis, and run_study takes the same lock again inside (an flock
#: is per open file, so a second open in this process would lock itself out)
_LOCKS: dict[str, FolderLock] = {}
_LOCKS_GUARD = threading.Lock()


def check_output_folder(out: Path) -> None:
    """Refuse an ``--out`` that can never be a results folder, before anything is created."""
    out = Path(out)
    if out.is_symlink() and not out.exists():
        raise StudyError(
            f"{out}: is a symbolic link to {os.readlink(out)}, which does not exist "
            "(expected an output folder: create its target, or choose another --out)"
        )
    if out.exists() and not out.is_dir():
        raise StudyError(f"{out}: exists and is not a folder (expected an output folder)")


def lock_folder(out: Path, study: bool = True) -> FolderLock:
    """Hold ``out`` exclusively until ``release``; refuse at once if another process does.

    The lock is an ``flock`` on ``<out>/.lock``, which holds the holder's PID for the
    refusal message. The OS drops it when the holder dies (even by SIGKILL), so a
    killed study can be resumed without clearing anything by hand. The file itself
    stays: removing it would let a process that opened the old file and one that
    creates a new one both believe they hold the folder. ``study``: ``out`` is to be
    a study's folder, so a folder of other files is refused before a lock file is
    put into it.
    """
    out = Path(out)
    check_output_folder(out)
    foreign = study and out.is_dir() and not (out / MANIFEST).exists()
    if foreign and any(child.name != LOCK for child in out.iterdir()):
        raise StudyError(_NOT_A_STUDY.format(out=out, manifest=MANIFEST))
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(
            f"{out}: cannot create the output folder: {exc.strerror} "
            "(expected a folder you can write to; choose another --out)"
        ) from None
    key = os.path.realpath(out)
    # inside a folder another study writes (a sweep's cell): that study may replace it
    for parent in Path(key).parents:
        # only a study's own lock counts: another tool's .lock up the tree is not ours
        holder = _held_elsewhere(parent) if (parent / MANIFEST).is_file() else None
        if holder is not None:
            raise StudyError(
                f"{out}: is inside {parent}, which another mission-sim process (PID {holder}) "
                "is writing; nothing was changed (wait for it to finish, or choose another --out)"
            )
    with _LOCKS_GUARD:
        held = _LOCKS.get(key)
        if held is not None:
            held.count += 1
            return held
        try:
            import fcntl
        except ImportError:  # no flock here (Windows): studies are not protected
            _LOCKS[key] = FolderLock(key, None)
            return _LOCKS[key]
        try:
            fd = os.open(out / LOCK, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise StudyError(
                f"{out}: cannot write into the output folder: {exc.strerror} "
                "(expected a folder you can write to; choose another --out)"
            ) from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise StudyError(
                f"{out}: in use by another mission-sim process (PID {holder}); "
                "nothing was changed (wait for it to finish, or choose another --out)"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _LOCKS[key] = FolderLock(key, fd)
        return _LOCKS[key]


def _held_elsewhere(folder: Path) -> str | None:
    """The PID of another process holding ``folder``'s lock, or None (a probe: a
    shared lock taken and dropped at once)."""
    if not (folder / LOCK).is_file() or os.path.realpath(folder) in _LOCKS:
        return None
    try:
        import fcntl

        fd = os.open(folder / LOCK, os.O_RDONLY)
    except (ImportError, OSError):
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
    finally:
        os.close(fd)
    return None


_NOT_A_STUDY = (
    "{out}: folder is not empty and is not a mission-sim study (no {manifest}); "
    "refusing to delete its contents, even with --force (choose a new or empty --out)"
)


def _manifest(scenario: Scenario) -> dict[str, Any]:
    return {
        "scenario": scenario.name,
        "fingerprint": scenario.fingerprint(),
        "seed": scenario.seed,
        "runs": scenario.runs,
    }


def prepare_output(scenario: Scenario, out: Path, resume: bool, force: bool) -> None:
    """Check the output folder: refuse to mix studies, clear it for a fresh start.

    ``resume`` continues the study in ``out`` (an absent or empty folder simply
    starts it); ``force`` replaces another study's results, but never the contents
    of a folder that is not a mission-sim study at all. Without either, a folder
    that already holds runs of this same study is refused rather than emptied: the
    runs could be hours of work. The caller holds ``out``'s lock (``lock_folder``).
    """
    manifest_path = out / MANIFEST
    check_output_folder(out)
    existing = None
    if manifest_path.exists():
        try:
            existing = json.loads(manifest_path.read_text())
        except (OSError, ValueError):
            existing = {}
    non_empty = out.exists() and any(child.name != LOCK for child in out.iterdir())
    mine = _manifest(scenario)
    if resume and non_empty:
        if existing is None:
            raise StudyError(f"{out}: nothing to resume (no {MANIFEST} in this folder)")
        if existing.get("fingerprint") != mine["fingerprint"]:
            what = "scenario"
            if existing.get("seed") != mine["seed"]:
                what = f"seed (was {existing.get('seed')}, now {mine['seed']})"
            elif existing.get("runs") != mine["runs"]:
                what = f"number of runs (was {existing.get('runs')}, now {mine['runs']})"
            elif existing.get("scenario") != mine["scenario"]:
                what = f"scenario (was {existing.get('scenario')!r}, now {mine['scenario']!r})"
            raise StudyError(
                f"{out}: cannot resume: the {what} changed since this study was started "
                "(resume with the same scenario and seed, use a new --out, or --force to start over)"
            )
        _clean_stale(out)
        return
    if non_empty and existing is None:
        raise StudyError(_NOT_A_STUDY.format(out=out, manifest=MANIFEST))
    foreign = existing is not None and existing.get("fingerprint") != mine["fingerprint"]
    if non_empty and foreign and not force:
        raise StudyError(
            f"{out}: folder is not empty and holds another study's results "
            f"({existing.get('scenario')!r}, seed {existing.get('seed')}) "
            "(choose another --out, --resume to continue the same study, or --force to overwrite)"
        )
    if non_empty and not foreign and not force:
        kept = finished_runs(scenario, out)
        total = sum(c.scenario.runs for c in expand_sweep(scenario))
        if kept:
            state = "all" if kept >= total else f"{kept} of"
            raise StudyError(
                f"{out}: already holds {state} {total} run(s) of this study; nothing was "
                "deleted (--resume continues it and reruns only what is missing; "
                "--force deletes them and starts over)"
            )
    if non_empty:
        # a cell folder under it may be another process's study: then nothing goes
        for child in out.iterdir():
            holder = _held_elsewhere(child) if child.is_dir() else None
            if holder is not None:
                raise StudyError(
                    f"{child}: in use by another mission-sim process (PID {holder}); "
                    f"nothing in {out} was deleted (wait for it to finish, or choose another --out)"
                )
        for child in out.iterdir():
            if child.name == LOCK:
                continue  # held by this study
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        ledger.atomic_write(manifest_path, json.dumps(mine, indent=2) + "\n")
    except OSError as exc:
        raise StudyError(
            f"{out}: cannot write into the output folder: {exc.strerror} "
            "(expected a folder you can write to; choose another --out)"
        ) from None


def _clean_stale(out: Path) -> None:
    """Remove what a killed study may leave: half-written temporary files (never
    under a final name: writes are atomic) and in-progress markers."""
    shutil.rmtree(out / MARKERS, ignore_errors=True)
    for tmp in out.rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)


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


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group; the parent alone decides what stops
    # (and workers would otherwise each print a KeyboardInterrupt traceback).
    # SIGTERM is how the parent stops a worker: a forked worker inherits the
    # parent's deferring handler, under which it would ignore it and run on.
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _drop_inherited_locks()
    _die_with_parent()


def _drop_inherited_locks() -> None:
    """A forked worker closes its copies of the parent's folder locks.

    An flock lasts while any descriptor of it is open: a worker left behind by a
    parent killed with SIGKILL would otherwise hold the folder, and refuse its
    resume, for as long as it lives. Only closed, never unlocked (that would
    release the parent's lock), and without the guard, which another thread of
    the parent may have held at the fork.
    """
    for held in list(_LOCKS.values()):
        if held.fd is not None:
            os.close(held.fd)
            held.fd = None
    _LOCKS.clear()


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


def _local_executor(jobs: int, isolate: bool = False) -> cf.Executor:
    """In-process for one job; a process pool otherwise, or whenever ``isolate``
    (a run that may kill its process must not take the study with it)."""
    if jobs <= 1 and not isolate:
        return InlineExecutor()
    import multiprocessing as mp

    # forkserver/spawn would re-import everything per worker; fork is fast and safe here
    # because workers only run pure computations.
    method = "fork" if "fork" in mp.get_all_start_methods() else None
    ctx = mp.get_context(method) if method else None
    return cf.ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, initializer=_ignore_sigint)


class InlineExecutor(cf.Executor):
    """Runs tasks in the calling process when submitted: jobs=1, debuggers, tests."""

    def submit(self, fn: Callable, /, *args, **kwargs) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(fn(*args, **kwargs))
        except (KeyboardInterrupt, SystemExit):
            raise  # stop now, not after every other submitted task has run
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
    keep: tuple[str, ...] = (),
    background: bool = False,
    on_notice: Callable[[str], None] | None = None,
) -> StudyReport:
    """Run every run of every cell, streaming results to ``out``.

    ``executor`` (any ``concurrent.futures.Executor``) overrides ``jobs``; the
    default is a process pool with one worker per core (``jobs``). ``keep`` names
    ledger columns to hand back in memory as well (``StudyReport.take_kept``), as
    long as they fit in KEEP_BYTES. With ``background``, the parts are joined into
    the ledger in a thread after return: call ``StudyReport.wait()`` before reading it,
    or ``StudyReport.check()`` to also confirm each ledger matches its manifest.
    ``on_notice`` hears what the user should know at once (kept parts that failed
    verification and are rerun). Raises StudyIncomplete when the disk refuses a
    write (full, over quota, over the file-size limit): what was committed is kept.

    ``out`` is locked (``lock_folder``) from the first check until its ledgers are
    written: another process is refused at once with ``StudyError``.
    """
    out = Path(out)
    lock = lock_folder(out)
    try:
        return _run_study(
            scenario,
            out,
            lock,
            jobs,
            executor,
            resume,
            force,
            on_progress,
            keep,
            background,
            on_notice,
        )
    except BaseException:
        lock.release()
        raise


def _run_study(
    scenario: Scenario,
    out: Path,
    lock: FolderLock,
    jobs: int | None,
    executor: cf.Executor | None,
    resume: bool,
    force: bool,
    on_progress: Callable[[int, int], None] | None,
    keep: tuple[str, ...],
    background: bool,
    on_notice: Callable[[str], None] | None,
) -> StudyReport:
    prepare_output(scenario, out, resume, force)
    cells = expand_sweep(scenario)
    compress = scenario.output.compress
    outputs = [CellOutput(c, out / c.name if c.name else out, compress) for c in cells]
    try:
        ledger.atomic_write(out / "scenario.resolved.yaml", _top_resolved(scenario))
        for c in outputs:
            _write_cell_metadata(c)
        if scenario.sweep is not None:
            _write_sweep_index(out, outputs)
    except OSError as exc:
        raise StudyIncomplete(f"{out}: cannot write the study's files: {_os_error(exc)}") from None

    jobs = jobs or os.cpu_count() or 1
    pending = _Plan()
    report = StudyReport(out, outputs, runs_total=sum(c.cell.scenario.runs for c in outputs))
    if keep and sum(_kept_bytes_estimate(c.cell.scenario, keep) for c in outputs) > KEEP_BYTES:
        keep = ()
    if keep:
        report.kept = {
            c.cell.name: ledger.ColumnStore(KEEP_BYTES, _rows_estimate(c.cell.scenario))
            for c in outputs
        }
    for c in outputs:
        if resume and c.complete:
            report.runs_resumed += c.cell.scenario.runs
            shutil.rmtree(c.parts, ignore_errors=True)  # left if killed just after the join
            continue
        if not resume and c.parts.exists():
            shutil.rmtree(c.parts)
        if resume:
            _verify_cell(c, report, on_notice)
        report.runs_resumed += len(c.verified)
        _plan_cell(pending, c, jobs, keep, local=executor is None)
    report.runs_done = report.runs_resumed
    if on_progress:
        on_progress(report.runs_done, report.runs_total)
    by_name = {c.cell.name: c for c in outputs}

    interrupts = _DeferredInterrupt()
    results = _run_tasks(pending, executor, jobs, report, interrupts)
    try:
        interrupts.__enter__()
        for result in results:
            c = by_name[result.cell]
            if result.error is not None:
                if result.storage:
                    raise _disk_refused(report, result.error)
                report.failures.append((result.cell, result.run, result.error))
                continue
            if not result.written:
                try:
                    result = commit_part(c.folder, result, c.fingerprint)
                except OSError as exc:
                    raise _disk_refused(report, _os_error(exc)) from None
            c.verified[result.run] = result.part
            _keep(report, result)
            report.runs_done += 1
            if on_progress:
                on_progress(report.runs_done, report.runs_total)
    except BaseException:
        # Ctrl-C (or any error): stop the workers now; finished runs are on disk
        report.interrupted = True
        _quiet_sigint(results.close)
        raise
    finally:
        results.close()
        interrupts.__exit__()
        if report.interrupted or not background:
            _finish(outputs, report)
    if background:
        # joining 1.2 GB of parts is kernel copying and disk waits, not Python: the
        # caller's analysis (from the kept columns) runs meanwhile on the other core
        report._finisher = _Finisher(outputs, report, lock)
    else:
        lock.release()
    return report


def _verify_cell(
    c: CellOutput, report: StudyReport, on_notice: Callable[[str], None] | None
) -> None:
    """Resume: keep only the parts that match their records, and say which did not."""
    if c.ledger_path.exists() and not (c.folder / FAILED).exists():
        problem = c.ledger_problem()
        if problem is not None and on_notice:
            on_notice(f"{problem}; writing it again")
    rejected = c.verify_kept()
    report.rejected.extend((c.cell.name, run, why) for run, why in rejected)
    if rejected and on_notice:
        where = f" of cell {c.cell.name}" if c.cell.name else ""
        listed = "; ".join(f"run {run}: {why}" for run, why in rejected[:10])
        more = f"; and {len(rejected) - 10} more" if len(rejected) > 10 else ""
        on_notice(
            f"{len(rejected)} kept part(s){where} failed verification ({listed}{more}); "
            "rerunning them"
        )


def _plan_cell(plan: _Plan, c: CellOutput, jobs: int, keep: tuple[str, ...], local: bool) -> None:
    """Add the tasks of a cell's runs not yet verified, made lazily as they are asked for."""
    cell = c.cell.scenario
    done = frozenset(c.verified)
    count = cell.runs - len(done)
    lockstep = cell.failures.mode == "periodic"
    per_run = _requests_per_run(cell) * len(cell.actors)
    folder = str(c.folder) if local else None

    def tasks() -> Iterator[Task]:
        data = cell.model_dump(mode="json")  # shared by the cell's tasks, not copied
        todo = (r for r in range(cell.runs) if r not in done)
        for b in blocks(todo, jobs, lockstep, per_run, count=count):
            yield Task(c.cell.name, b, data, c.fingerprint, folder, keep)

    plan.add(tasks, _count_blocks(count, jobs, lockstep, per_run))


def _os_error(exc: OSError) -> str:
    """An OSError as the user needs it: what failed, on which file, no traceback."""
    text = exc.strerror or str(exc)
    return f"{text}: {exc.filename}" if exc.filename else text


def _disk_refused(report: StudyReport, detail: str) -> StudyIncomplete:
    # counted on disk: a block's runs committed before the refused one are kept too
    kept = sum(c.cell.scenario.runs if c.complete else len(c.done_runs()) for c in report.cells)
    report.disk_error = detail
    return StudyIncomplete(
        f"{report.out}: stopped: the disk refused to write a run's results ({detail}); "
        f"{kept} of {report.runs_total} run(s) are committed and kept; "
        "free some space (or raise the file-size limit)"
    )


class _Finisher:
    """``_finish`` in a thread; ``join`` waits for it and re-raises what it raised."""

    def __init__(self, outputs: list[CellOutput], report: StudyReport, lock: FolderLock) -> None:
        self.error: BaseException | None = None
        self.lock = lock  # released once the ledgers are written, not when run_study returns
        # not a daemon: an interpreter exiting (even on Ctrl-C) lets it complete
        self.thread = threading.Thread(
            target=self._run, args=(outputs, report), name="mission-sim-finish"
        )
        self.thread.start()

    def _run(self, outputs: list[CellOutput], report: StudyReport) -> None:
        try:
            _finish(outputs, report)
        except BaseException as exc:  # handed to join()
            self.error = exc
        finally:
            self.lock.release()

    def join(self) -> None:
        self.thread.join()
        if self.error is not None:
            raise self.error


def _requests_per_run(scenario: Scenario) -> int:
    """Failure requests of one run in study mode (every robot every ``every_ticks``)."""
    return (
        scenario.clock.duration_ticks
        // scenario.failures.every_ticks
        * len(scenario.failures.robots)
    )


def _rows_estimate(scenario: Scenario) -> int:
    """Ledger rows of a cell in study mode (0 where it depends on the run: task mode)."""
    if scenario.failures.mode != "periodic":
        return 0
    return _requests_per_run(scenario) * len(scenario.policies) * scenario.runs


def _kept_bytes_estimate(scenario: Scenario, keep: tuple[str, ...]) -> int:
    """About the bytes the kept columns of a cell take (floats 8, codes and counters 1-4;
    the baseline's eight digest columns average 5.3).

    Used to skip keeping up front when it cannot fit; ``ColumnStore`` holds the exact cap.
    """
    return _rows_estimate(scenario) * 6 * len(keep)


def _keep(report: StudyReport, result: TaskResult) -> None:
    store = report.kept.get(result.cell)
    if store is not None and result.kept is not None:
        store.add(result.run, result.kept)


class _DeferredInterrupt:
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

    def __enter__(self) -> _DeferredInterrupt:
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


def _quiet_sigint(action: Callable[[], None]) -> None:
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


def _top_resolved(scenario: Scenario) -> str:
    if scenario.sweep is None:
        return scenario.resolved_yaml()
    import yaml

    return yaml.safe_dump(scenario._source, sort_keys=False)


def _finish(outputs: list[CellOutput], report: StudyReport) -> None:
    """Join each complete cell's verified parts into its ledger; record failures.

    Order matters for resume: the failure list is written before a partial ledger,
    the ledger's record after the ledger, and the failure list removed only after
    both, so ``CellOutput.complete`` never mistakes a partial ledger for a whole one.
    A disk that refuses a write is noted in ``report.unwritten`` (``check`` reports
    it); the parts stay for ``--resume``.
    """
    if report.interrupted:
        if report.disk_error is not None:
            # workers stopped mid-write leave temporary files (never a final name)
            for tmp in report.out.rglob(".*.tmp"):
                tmp.unlink(missing_ok=True)
        return  # incomplete: keep the parts for --resume
    for c in outputs:
        if not c.verified and c.complete:
            continue  # finished by an earlier invocation (resume)
        failed = {run for cell, run, _ in report.failures if cell == c.cell.name}
        missing = failed - c.verified.keys()
        if len(c.verified) + len(missing) < c.cell.scenario.runs:
            continue  # incomplete: keep the parts for --resume
        try:
            _join(c, report, sorted(missing))
        except OSError as exc:
            report.unwritten.append((c.cell.name, _os_error(exc)))


def _join(c: CellOutput, report: StudyReport, missing: list[int]) -> None:
    header_path = c.parts / HEADER
    if missing:
        _write_failures(c, report)
    if not c.verified:
        return  # every run failed: nothing to join
    if not header_path.exists():
        raise FileNotFoundError(errno.ENOENT, "the parts' header is missing", str(header_path))
    header = header_path.read_bytes()
    runs = sorted(c.verified)
    combined = hashlib.sha256(b"mission-sim ledger\0" + header)
    rows = 0
    for run in runs:
        _, part_rows, digest = parse_part_name(c.verified[run])
        combined.update(digest.encode())
        rows += part_rows
    c.record_path.unlink(missing_ok=True)  # a ledger being replaced has no record
    ledger.concatenate(
        c.ledger_path, header.decode(), [c.parts / c.verified[r] for r in runs], c.compress
    )
    if not c.ledger_path.exists():
        return  # no record, parts kept: ``check`` says the ledger is missing
    record = {
        "ledger": c.ledger_path.name,
        "runs": c.cell.scenario.runs,
        "joined": len(runs),
        "missing": missing,
        "rows": rows,
        "bytes": c.ledger_path.stat().st_size,
        "digest": combined.hexdigest()[:32],
    }
    ledger.atomic_write(c.record_path, json.dumps(record, indent=1) + "\n")
    if not missing:
        (c.folder / FAILED).unlink(missing_ok=True)
        shutil.rmtree(c.parts, ignore_errors=True)


def _write_failures(c: CellOutput, report: StudyReport) -> None:
    ledger.atomic_write(
        c.folder / FAILED,
        "run,error\n"
        + "".join(
            f"{run},{json.dumps(err)}\n"
            for cell, run, err in report.failures
            if cell == c.cell.name
        ),
    )


def _run_tasks(
    tasks: _Plan | list[Task],
    executor: cf.Executor | None,
    jobs: int,
    report: StudyReport,
    interrupts: _DeferredInterrupt | None = None,
) -> Iterator[TaskResult]:
    """Yield results as tasks finish, retrying each failed or crashed run once.

    When a worker process dies, every unfinished future of its pool fails, so the
    culprit is unknown. Runs that had started (a marker file says so) count an
    attempt and are retried alone in a one-worker pool, where a second crash names
    the run exactly; runs that had not started are resubmitted without penalty.
    A run that crashes a process is never retried in the study's own process.
    ``tasks`` are taken one at a time as workers free up (``_Plan``); only runs that
    failed or crashed are remembered, so memory does not grow with the study.
    """
    attempts: dict[tuple[str, int], int] = {}  # runs that failed or crashed, not all runs
    markers = report.out / MARKERS
    isolate = executor is None and jobs > 1
    fresh: _Plan | list[Task] = tasks
    suspects: list[Task] = []

    def failed(cell: str, run: int, error: str) -> TaskResult:
        return TaskResult(cell, run, None, 0, None, None, None, error=error)

    def tried(task: Task) -> bool:
        return any(attempts.get((task.cell, r), 0) > 0 for r in task.runs)

    while len(fresh) or suspects:
        batches = ([fresh] if len(fresh) else []) + [[t] for t in suspects]
        queue: list[Task] = []
        for batch in batches:
            width = jobs if batch is fresh else 1
            for task, results, exit_code in _run_batch(
                batch, executor, width, markers, isolate, interrupts
            ):
                if results is None:  # the worker process died
                    started = _marker(markers, task).exists()
                    _marker(markers, task).unlink(missing_ok=True)
                    if not started:
                        queue.append(task)
                        continue
                    for one in task.alone():  # retried one by one: a crash then names its run
                        key = (one.cell, one.run)
                        attempts[key] = attempts.get(key, 0) + 1
                        if len(task.runs) == 1:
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
                _marker(markers, task).unlink(missing_ok=True)
                for result in results:
                    key = (task.cell, result.run)
                    if result.error is not None and not result.storage:
                        attempts[key] = attempts.get(key, 0) + 1
                        if attempts[key] < MAX_ATTEMPTS:
                            queue.append(dataclasses.replace(task, runs=(result.run,)))
                            continue
                    yield result
        fresh = [t for t in queue if not tried(t)]
        suspects = [t for t in queue if tried(t)]
    shutil.rmtree(markers, ignore_errors=True)


def _marker(folder: Path, task: Task) -> Path:
    return folder / f"{task.cell or '_'}-{task.run:06d}-{len(task.runs)}"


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
    batch: list[Task],
    executor: cf.Executor | None,
    width: int,
    markers: Path,
    isolate: bool,
    interrupts: _DeferredInterrupt | None = None,
) -> Iterator[tuple[Task, list[TaskResult] | None, int | None]]:
    """(task, results, exit code) as each finishes; results None when its worker died.

    Tasks are submitted a few at a time, so that results are committed as they
    arrive whatever the executor (the in-process one runs a task on submit) and an
    interrupted study has no backlog to cancel.
    """
    markers.mkdir(parents=True, exist_ok=True)
    interrupts = interrupts or _DeferredInterrupt()
    interrupts.check()
    interrupts.defer = True  # from here until the pool is shut down
    pool = executor or _local_executor(min(width, len(batch)), isolate)
    if isinstance(pool, InlineExecutor):
        interrupts.defer = False  # no pool internals to protect: stop mid-run
    window = max(2 * width, 64) if executor is not None else 2 * width
    if isinstance(pool, InlineExecutor):
        window = 1  # it runs a task on submit: submit the next only when asked
    todo = iter(batch)
    running: dict[cf.Future, Task] = {}
    finished = False
    # the pool forgets its processes once broken; keep our own references
    processes: dict = {}

    unsent: list[Task] = []

    def refill() -> None:
        for task in todo:
            marker = str(_marker(markers, task)) if executor is None else None
            try:
                running[pool.submit(execute_marked, task, marker)] = task
                processes.update(getattr(pool, "_processes", None) or {})
            except (BrokenProcessPool, RuntimeError):
                # a worker died: this pool takes no more work; the caller resubmits
                unsent.append(task)
                unsent.extend(todo)
                return
            if len(running) >= window:
                break

    watch = _WorkerWatch(executor)
    try:
        refill()
        while running:
            done, _ = cf.wait(running, timeout=0.1, return_when=cf.FIRST_COMPLETED)
            interrupts.check()
            watch.check(bool(done))
            for future in done:
                task = running.pop(future)
                try:
                    yield task, future.result(), None
                except BrokenProcessPool:
                    yield task, None, _dead_exit_code(processes)
                except Exception as exc:  # the executor itself failed this task
                    failures = [
                        TaskResult(task.cell, r, None, 0, None, None, None, error=repr(exc))
                        for r in task.runs
                    ]
                    yield task, failures, None
            refill()
        for task in unsent:
            yield task, None, None  # never started: resubmitted without counting an attempt
        finished = True
    finally:
        if executor is None:
            if not finished:
                _stop_workers(pool, processes)
            pool.shutdown(wait=True, cancel_futures=True)
        else:
            for future in running:
                future.cancel()
        interrupts.defer = False


class _WorkerWatch:
    """Stops a study whose cluster has had no worker for DASK_WORKER_WAIT seconds.

    A Dask scheduler keeps the tasks of dead workers waiting for new ones, forever;
    a local pool instead fails its futures when a worker dies, so only executors with
    a Dask client are watched. Probed at most once a second, and only while no task
    finishes: a study that makes progress pays nothing.
    """

    def __init__(self, executor: cf.Executor | None) -> None:
        self.client = getattr(executor, "_client", None)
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


def _stop_workers(pool: cf.Executor, processes: dict) -> None:
    """Interrupted: stop runs in progress now (they would not be kept anyway)."""
    workers = {**processes, **(getattr(pool, "_processes", None) or {})}
    for process in workers.values():
        if process.exitcode is None:
            process.terminate()
    for process in workers.values():
        process.join(timeout=10)
    # A worker killed half-way through sending its result leaves the pool's reader
    # thread waiting for bytes that never come, and shutdown() waiting for it
    # forever. The workers are gone, so closing our own copy of the pipe's write end
    # turns that wait into end-of-file, which the pool handles as a broken pool.
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is not None:
        writer.close()


def execute_marked(task: Task, marker: str | None) -> list[TaskResult]:
    """``execute`` with a marker file present while the run is in progress."""
    if marker is None:
        return execute(task)
    Path(marker).touch()
    result = execute(task)
    Path(marker).unlink(missing_ok=True)
    return result
