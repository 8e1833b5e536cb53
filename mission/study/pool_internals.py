"""How the supervisor sees an executor's workers: public APIs first.

A process pool's workers are this process's ``multiprocessing`` children
(``multiprocessing.active_children()``, public): those started after the pool was made
are its workers, and keeping the ``Process`` objects keeps their exit codes after the
pool forgets them. Two things have no public way: unblocking a process pool's result
reader after a worker died half-way through sending (``unblock_result_reader``), and a
Dask ``ClientExecutor``'s client (``dask_client``, to notice a cluster with no worker
left). Both are read with ``getattr`` and a default, so a version that renamed them
degrades to a slower shutdown or an unwatched cluster, not a failure.
"""

from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
from typing import Any


class PoolChildren:
    """The worker processes of pools made after this snapshot, by PID."""

    def __init__(self) -> None:
        self._before = {p.pid for p in multiprocessing.active_children()}
        self.processes: dict[int, Any] = {}

    def update(self) -> dict[int, Any]:
        """Add the children started since the snapshot; returns every one seen."""
        for process in multiprocessing.active_children():
            if process.pid not in self._before:
                self.processes.setdefault(process.pid, process)
        return self.processes


def unblock_result_reader(pool: cf.Executor) -> None:
    """Close the parent's copy of the pool's result pipe's write end.

    A worker killed half-way through sending its result leaves the pool's reader
    thread waiting for bytes that never come, and ``shutdown()`` waiting for it
    forever. Once the workers are gone, closing this end turns that wait into
    end-of-file, which the pool handles as a broken pool.
    """
    writer = getattr(getattr(pool, "_result_queue", None), "_writer", None)
    if writer is not None:
        writer.close()


def dask_client(executor: cf.Executor | None) -> Any:
    """The Dask client behind a ``ClientExecutor``, or None for any other executor
    (Dask offers no public way from the executor to its client)."""
    return getattr(executor, "_client", None)
