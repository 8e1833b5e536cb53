"""Memory a study takes, known before it runs: its blocks, its kept columns, and the
peak of each worker, from the scenario alone (no pandas, nothing run).

``validate`` prints the estimate of every study; ``run`` refuses one whose workers
would not fit in the memory available (``--ignore-memory`` tries anyway). The
per-request and per-row costs are measured (tests/test_memory_estimate.py holds
the estimate within 25% of a real run's peak), not derived: a change to the engine
or to the ledger formatter that moves them fails that test, which says by how much.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

from ledger.contract import COLUMN_TYPES, TASK_COLUMNS
from mission.config import LEDGER_ROW_BYTES, Scenario, events_per_run_bound, expand_sweep

#: most runs one item steps in lockstep (study mode, ``mission.engine.lockstep``): wider blocks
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

# A worker's peak, measured with ru_maxrss on one core of the development machine
# (2 to 16 actors, 1 to 3 policies, 1 to 8 runs, 7,400 to 1,020,000 requests per run):
# the process with numpy, pandas, the engine and the formatter imported (no Numba
# since issue 26: 190 MiB, not 262); each request of the block's runs, per actor (the
# tape: 97 bytes per actor and request, its noise; the world's histories while it is
# read) and per policy (the kernel's buffers and records, then the run's columns,
# most of which are those records); each ledger row of the run being written (the
# columns of the engine's own, the kept columns). A long run's text and trace are
# written a slice at a time and never held whole (``mission.study.worker``), and its
# tape is dropped once decided but for what the rows read of it
# (``mission.engine.lockstep.iter_block``). With ``ANALYSIS_BYTES``, fitted to the
# peaks of whole studies (analysis and report.html included, 1 worker): a
# 1,020,924-row run (820 MB, 899 MB with output.format parquet; estimated 937 MB), a
# 136,123-row run (319 and 312 MB; 320 MB) and a block of eight 3-policy runs
# (307 MB; 279 MB): within 15% of each.
WORKER_BASE_BYTES = 190 * 2**20
#: what the study's own process adds after the runs, over their peak: the statistics and
#: report.html, whose timeline of the traced run reads trace.csv a chunk at a time
#: (analysis/timeline.py: a chunk, the run's requests and its lanes, whatever the run's
#: length). Measured with the peaks above: 38 MB over the runs' for the block of eight
#: 3-policy runs (the statistics 24 MB, the timeline 14 MB), under it for a 690-day run
#: (its process rose from 518 MB after the runs to 600 MB while drawing the timeline,
#: its runs' peak 783 MB; read whole, the trace took 160 bytes per request and actor
#: and set the peak at 1.48 GB)
ANALYSIS_BYTES = 25 * 2**20
REQUEST_ACTOR_BYTES = 75
REQUEST_POLICY_BYTES = 300
ROW_BYTES = 50


def _block_size(count: int, jobs: int, lockstep: bool, events_x_actors: int) -> int:
    if not lockstep:
        return 1
    by_memory = BLOCK_BYTES // max(events_x_actors * TAPE_BYTES_PER_EVENT_ACTOR, 1)
    return max(1, min(MAX_BLOCK, by_memory, -(-count // (2 * max(jobs, 1)))))


def requests_per_run(scenario: Scenario) -> int:
    """Failure requests of one run in study mode (every robot every ``every_ticks``)."""
    return (
        scenario.clock.duration_ticks
        // scenario.failures.every_ticks
        * len(scenario.failures.robots)
    )


def rows_estimate(scenario: Scenario) -> int:
    """Ledger rows of a cell in study mode (0 where it depends on the run: task mode)."""
    if scenario.failures.mode != "periodic":
        return 0
    return requests_per_run(scenario) * len(scenario.policies) * scenario.runs


#: bytes a kept value takes, by its column's type (``ledger.contract.COLUMN_TYPES``)
_KEPT_BYTES = {"float": 8, "int": 2, "str": 1, "bool": 1}


def kept_bytes_estimate(scenario: Scenario, keep: tuple[str, ...]) -> int:
    """About the bytes the kept columns of a cell take, by each column's stored type:
    floats 8; run and event counters 2 (the smallest unsigned type that fits: uint8 or
    uint16 up to 65,535 runs and events); category codes and booleans 1. Task-mode
    columns exist only in task mode (a study-mode ledger has none to keep).

    Used to skip keeping up front when it cannot fit; ``ColumnStore`` holds the exact
    cap. (Counting 6 bytes for every kept column, as before, put the 500-run baseline
    over the cap once the digest kept cost and actor: its analysis then parsed the
    1.2 GB ledger again instead of using the 243 MB it could have kept.)
    """
    task_mode = scenario.failures.mode == "tasks"
    per_row = sum(
        _KEPT_BYTES[COLUMN_TYPES.get(c, "float")]
        for c in keep
        if task_mode or c not in TASK_COLUMNS
    )
    return rows_estimate(scenario) * per_row


@dataclass(frozen=True)
class MemoryEstimate:
    """A study's memory, estimated from its scenario and the workers it runs on."""

    #: the peak of one worker (the largest of the study's cells)
    worker_bytes: int
    #: processes running runs at once
    workers: int
    #: the study's own process beside its workers: the kept columns, its analysis after
    #: the runs (and, with a process pool, its own imports)
    parent_bytes: int
    #: ledger rows of the whole study (task mode: its expected count)
    rows: int
    #: the ledger's size on disk, as CSV text
    ledger_bytes: int

    @property
    def total_bytes(self) -> int:
        return self.workers * self.worker_bytes + self.parent_bytes

    def text(self) -> str:
        """``ledger about 255 MB (1,020,924 rows); peak memory about 863 MB per worker,
        889 MB in all with 1 worker``"""
        workers = "1 worker" if self.workers == 1 else f"{self.workers} workers"
        return (
            f"ledger about {size_text(self.ledger_bytes)} ({self.rows:,} rows); peak memory "
            f"about {size_text(self.worker_bytes)} per worker, {size_text(self.total_bytes)} "
            f"in all with {workers}"
        )


def size_text(n: float) -> str:
    """Bytes as a person reads them: ``233 MB``, ``3.2 GB`` (powers of 1000)."""
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= scale:
            value = n / scale
            return f"{value:.1f} {unit}" if value < 10 else f"{value:,.0f} {unit}"
    return f"{int(n)} bytes"


def _cell_rows_per_run(scenario: Scenario) -> int:
    """One run's ledger rows: exact in study mode, the expected count in task mode
    (the validator's bound assumes every subtask 4x shorter than its mean)."""
    if scenario.failures.mode == "periodic":
        return requests_per_run(scenario) * len(scenario.policies)
    return int(events_per_run_bound(scenario) / 4) * len(scenario.policies)


def estimate_memory(
    scenario: Scenario, jobs: int | None = None, keep: tuple[str, ...] = ()
) -> MemoryEstimate:
    """The study's memory with ``jobs`` workers (default: one per core); ``keep``: the
    columns the study hands back in memory (``run_study(keep=...)``)."""
    jobs = jobs or os.cpu_count() or 1
    worker = rows = kept = items = 0
    for cell in expand_sweep(scenario):
        s = cell.scenario
        lockstep = s.failures.mode == "periodic"
        per_run = _cell_rows_per_run(s)
        requests = per_run // max(len(s.policies), 1)
        actors = len(s.actors)
        block = _block_size(s.runs, jobs, lockstep, requests * actors)
        per_request = actors * REQUEST_ACTOR_BYTES + len(s.policies) * REQUEST_POLICY_BYTES
        peak = WORKER_BASE_BYTES + block * requests * per_request + per_run * ROW_BYTES
        worker = max(worker, peak)
        rows += per_run * s.runs
        kept += kept_bytes_estimate(s, keep)
        items += -(-s.runs // block)
    workers = max(1, min(jobs, items))
    parent = min(kept, KEEP_BYTES) + ANALYSIS_BYTES + (WORKER_BASE_BYTES if workers > 1 else 0)
    return MemoryEstimate(worker, workers, parent, rows, rows * LEDGER_ROW_BYTES)


def available_memory() -> int | None:
    """Bytes of memory this machine can give without swapping (Linux ``MemAvailable``),
    or None where that is not known."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):
        return None


def memory_problem(estimate: MemoryEstimate, available: int | None) -> str | None:
    """Why the study would not fit in ``available`` bytes, or None (also when unknown)."""
    if available is None or estimate.total_bytes <= available:
        return None
    fewer = ""
    if estimate.workers > 1:
        fits = (available - estimate.parent_bytes) // max(estimate.worker_bytes, 1)
        if fits >= 1:
            fewer = f"--jobs {fits}, "
    return (
        f"the study needs about {size_text(estimate.total_bytes)} of memory and "
        f"{size_text(available)} is available ({estimate.text()}); nothing was run "
        f"(expected a study that fits: {fewer}fewer or shorter runs, fewer policies, or "
        "--ignore-memory to try anyway)"
    )
