"""Planning: a study's runs as work items, blocks of runs made lazily as executors ask.

A *work item* is plain data (a resolved scenario mapping, a cell name and its runs),
never a SimPy object, so any ``concurrent.futures.Executor`` can run it: the
in-process one for ``jobs=1``, a process pool, or a Dask cluster's executor.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from mission.memory import (  # the sizes of blocks and of kept columns: one home
    BLOCK_BYTES,
    MAX_BLOCK,
    TAPE_BYTES_PER_EVENT_ACTOR,
    _block_size,
    kept_bytes_estimate,
    requests_per_run,
    rows_estimate,
)
from mission.study.folder import CellOutput
from mission.study.stopping import CellStop
from policies import registry


@dataclass(frozen=True, slots=True)
class WorkItem:
    """A block of runs of one cell, as plain picklable data."""

    cell: str
    runs: tuple[int, ...]
    scenario: dict[str, Any]
    fingerprint: str
    #: the cell's output folder: a worker that sees it (local processes, or a Dask
    #: worker on a machine sharing the disk: ``disk_token``) commits each run's part
    #: itself, so a block's rows never cross processes nor sit in memory all at once
    folder: str | None = None
    #: ledger columns the worker also returns as values (``LedgerFormatter.rows_and_read_back``)
    keep: tuple[str, ...] = ()
    #: plugin modules the worker imports before it reads the scenario (their policies
    #: register themselves): ``policies.registry.plugin_modules()`` of the submitter
    plugins: tuple[str, ...] = ()
    #: a remote executor's items: the text of ``folder``'s ``DISK_TOKEN_FILE``, written
    #: by the study. A worker that reads the same text there shares the study's disk
    #: and commits its parts itself; any other (another machine, or one with a folder
    #: of the same name that is not the study's) sends the part back. None: local
    #: processes, which always share it.
    disk_token: str | None = None

    @property
    def run(self) -> int:
        return self.runs[0]

    def alone(self) -> list[WorkItem]:
        """One work item per run (a failed block's runs are retried one by one)."""
        return [dataclasses.replace(self, runs=(r,)) for r in self.runs]


@dataclass(frozen=True, slots=True)
class WorkResult:
    """What a worker hands back for one run of a work item: its text, or its error."""

    cell: str
    run: int
    seed: int | None
    rows: int
    #: the run's part: CSV text, or a Parquet file's bytes (``format``)
    csv: str | bytes | None
    header: str | None
    trace_csv: str | bytes | None
    error: str | None = None
    written: bool = False  # the worker committed the part itself (WorkItem.folder)
    #: the WorkItem's ``keep`` columns, as read back from this run's ledger text
    kept: dict[str, Any] | None = None
    #: the committed part's file name, which carries its record (``part_name``)
    part: str | None = None
    #: the error was the disk refusing a write (STORAGE_ERRNOS): the study stops
    storage: bool = False
    #: ``output.format`` of the part: ``csv`` or ``parquet``
    format: str = "csv"
    #: task mode: the run's rows of ``tasks.csv`` (``COMPLETION_COLUMNS``, no header),
    #: committed as a second part; once committed, that part's file name
    completions: str | None = None
    completions_part: str | None = None


def blocks(
    runs: Iterable[int],
    jobs: int,
    lockstep: bool,
    events_x_actors: int = 0,
    count: int | None = None,
) -> Iterator[tuple[int, ...]]:
    """Split runs into items: blocks of up to MAX_BLOCK runs, at least two per worker.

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


def count_blocks(count: int, jobs: int, lockstep: bool, events_x_actors: int) -> int:
    """How many work items ``blocks`` makes of ``count`` runs, without making them."""
    return -(-count // _block_size(count, jobs, lockstep, events_x_actors))


class WorkPlan:
    """The study's items, made one at a time as the executor asks for them.

    Sized (the pool's width depends on how many items there are), but never a list:
    planning a billion runs takes the memory of planning ten. Cells come one after
    another, except that a cell under ``stop:`` whose next items lie past a look not
    yet taken lets the cells after it go first: those runs may not be needed, and
    another cell's are (the order changes no result, only the work wasted).
    """

    def __init__(self) -> None:
        self._cells: list[tuple[Callable[[], Iterator[WorkItem]], CellStop | None]] = []
        self._len = 0

    def add(
        self, items: Callable[[], Iterator[WorkItem]], count: int, stop: CellStop | None = None
    ) -> None:
        if count:
            self._cells.append((items, stop))
            self._len += count

    def __len__(self) -> int:
        return self._len

    def __iter__(self) -> Iterator[WorkItem]:
        if not any(stop is not None for _, stop in self._cells):
            return itertools.chain.from_iterable(make() for make, _ in self._cells)
        return self._by_looks()

    def _by_looks(self) -> Iterator[WorkItem]:
        # (cell's items, its rule, its next item) for the cells begun and not done;
        # cells are begun in order, only when every begun one is waiting on a look
        begun: list[tuple[Iterator[WorkItem], CellStop | None, list[WorkItem]]] = []
        later = iter(self._cells)
        while True:
            chosen = None
            for entry in list(begun):
                items, stop, peeked = entry
                if not peeked:
                    nxt = next(items, None)
                    if nxt is None:
                        begun.remove(entry)
                        continue
                    peeked.append(nxt)
                if stop is None or stop.certain(peeked[0].run):
                    chosen = entry
                    break
            if chosen is None:
                make = next(later, None)
                if make is not None:
                    begun.append((make[0](), make[1], []))
                    continue
                if not begun:
                    return
                chosen = begun[0]  # every cell waits on a look: run ahead on the first
            item = chosen[2].pop()
            if chosen[1] is None or chosen[1].wanted(item.run):
                yield item


def plan_cell(
    plan: WorkPlan,
    c: CellOutput,
    jobs: int,
    keep: tuple[str, ...],
    local: bool,
    disk_token: str | None = None,
    stop: CellStop | None = None,
) -> None:
    """Add the items of a cell's runs not yet verified, made lazily as they are asked for.

    ``local``: the executor's workers are this machine's processes; otherwise parts are
    committed by the workers that find ``disk_token`` in the cell's folder. ``stop``:
    the cell's ``stop:`` rule; no item spans one of its looks, and none is made once the
    cell has stopped."""
    cell = c.cell.scenario
    done = frozenset(c.verified)
    lockstep = cell.failures.mode == "periodic"
    per_run = requests_per_run(cell) * len(cell.actors)
    folder = str(c.folder) if local or disk_token is not None else None
    token = None if local else disk_token
    limit = stop.runs if stop is not None and stop.stopped else cell.runs
    edges = sorted({0, *(b for b in (stop.boundaries() if stop is not None else ()) if b < limit)})
    # (first, end, runs to make) of each stretch between looks, made lazily
    segments = [
        (a, b, b - a - sum(a <= r < b for r in done))
        for a, b in itertools.pairwise([*edges, limit])
    ]

    plugins = registry.plugin_modules()

    def items() -> Iterator[WorkItem]:
        data = cell.model_dump(mode="json")  # shared by the cell's items, not copied
        for a, end, n in segments:
            todo = (r for r in range(a, end) if r not in done)
            # under stop: a whole stretch between looks per item where memory allows
            # (a lockstep block's runs share their tapes: 10 runs in one item cost
            # far less than in four), since cells waiting on looks keep the workers busy
            size_for = n * 2 * max(jobs, 1) if stop is not None else n
            for b in blocks(todo, jobs, lockstep, per_run, count=size_for):
                if stop is not None and not stop.wanted(b[0]):
                    return  # the cell stopped: its later runs are not needed
                yield WorkItem(c.cell.name, b, data, c.fingerprint, folder, keep, plugins, token)

    count = sum(
        -(
            -n
            // _block_size(n * 2 * max(jobs, 1) if stop is not None else n, jobs, lockstep, per_run)
        )
        for _, _, n in segments
        if n
    )
    plan.add(items, count, stop)


__all__ = [
    "BLOCK_BYTES",
    "MAX_BLOCK",
    "TAPE_BYTES_PER_EVENT_ACTOR",
    "WorkItem",
    "WorkPlan",
    "WorkResult",
    "blocks",
    "count_blocks",
    "kept_bytes_estimate",
    "plan_cell",
    "requests_per_run",
    "rows_estimate",
]
