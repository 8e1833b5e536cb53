"""The one place that reaches into executors' private attributes.

``concurrent.futures.ProcessPoolExecutor`` offers no public way to see its worker
processes or to unblock its result reader, and Dask's ``ClientExecutor`` none to
reach its client; the supervisor needs all three to name a dead worker's exit code,
to stop workers on Ctrl-C, and to notice a cluster with no worker left. Each is
read with ``getattr`` and a default, so an executor without it (or a Python that
renamed it) degrades to "unknown" instead of failing the study.
"""

from __future__ import annotations

import concurrent.futures as cf
from typing import Any


def pool_processes(pool: cf.Executor) -> dict[int, Any]:
    """The pool's worker processes by PID (empty for executors without any)."""
    return getattr(pool, "_processes", None) or {}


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
    """The Dask client behind a ``ClientExecutor``, or None for any other executor."""
    return getattr(executor, "_client", None)
