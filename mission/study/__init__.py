"""Monte Carlo studies and sweeps, streamed to a results folder and resumable.

The modules, each importing only those above it:

- ``errors``: what a study raises (``StudyError``, ``StudyIncomplete``, ...);
- ``lock``: the folder lock, one writing process per results folder;
- ``folder``: the results folder (manifest, parts and their checksums, verification);
- ``plan``: a study's runs as work items, made lazily as executors ask for them;
- ``worker``: what a worker process does with a work item (run, format, commit);
- ``report``: ``StudyReport``, and joining verified parts into each cell's ledger;
- ``pool_internals``: the one place that reads executors' private attributes;
- ``supervisor``: executors, retries, crashed workers, signals, lost Dask workers;
- ``runner``: ``run_study``, which puts them together.
"""

from __future__ import annotations

from mission.study.errors import StudyError, StudyIncomplete, Terminated, WorkersGone
from mission.study.folder import CellOutput, finished_runs, part_digest, prepare_output
from mission.study.lock import FolderLock, check_output_folder, lock_folder
from mission.study.plan import (
    BLOCK_BYTES,
    MAX_BLOCK,
    WorkItem,
    WorkPlan,
    WorkResult,
    blocks,
    count_blocks,
)
from mission.study.report import StudyReport
from mission.study.runner import KEEP_BYTES, run_study
from mission.study.supervisor import DASK_WORKER_WAIT, MAX_ATTEMPTS, InlineExecutor
from mission.study.worker import STORAGE_ERRNOS, commit_part, execute

__all__ = [
    "BLOCK_BYTES",
    "DASK_WORKER_WAIT",
    "KEEP_BYTES",
    "MAX_ATTEMPTS",
    "MAX_BLOCK",
    "STORAGE_ERRNOS",
    "CellOutput",
    "FolderLock",
    "InlineExecutor",
    "StudyError",
    "StudyIncomplete",
    "StudyReport",
    "Terminated",
    "WorkItem",
    "WorkPlan",
    "WorkResult",
    "WorkersGone",
    "blocks",
    "check_output_folder",
    "commit_part",
    "count_blocks",
    "execute",
    "finished_runs",
    "lock_folder",
    "part_digest",
    "prepare_output",
    "run_study",
]
