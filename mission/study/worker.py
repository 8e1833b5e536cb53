"""What a worker process does with a work item: run it, format its rows, commit its parts."""

from __future__ import annotations

import collections
import concurrent.futures as cf
import contextlib
import dataclasses
import errno
import itertools
import os
import threading
import traceback
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ledger import files as ledger_files
from ledger import parquet as ledger_parquet
from ledger.contract import (
    DISK_TOKEN_FILE,
    EVENT,
    FLOAT_FORMAT,
    LEDGER_FILE_PARQUET,
    PARTS_DIR,
    PARTS_HEADER_FILE,
    POLICY,
    TRACE_FILE,
    completion_part_name,
    part_name,
)
from ledger.csvtext import LedgerFormatter, header_line, round_significant
from ledger.files import atomic_write
from ledger.links import refuse_link_write
from mission.actors import LOCATIONS
from mission.config import Scenario
from mission.engine.choose import iter_runs
from mission.engine.model import RequestModel
from mission.run_frames import trace_frame
from mission.study.folder import COMPLETIONS_HEADER, part_digest, part_hash
from mission.study.plan import WorkItem, WorkResult
from policies import registry

#: a disk that refuses writes: retrying a run, or running more, cannot help
STORAGE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EFBIG})


@dataclass(frozen=True, slots=True)
class _PreparedScenario:
    """What a worker process builds once per scenario and reuses for all its work items."""

    scenario: Scenario
    model: RequestModel
    #: one per process: formatting a study's runs one after another reuses the text of
    #: the columns they share (request times, shared context)
    formatter: LedgerFormatter


#: one scenario at a time is enough (a sweep's cells come one after another); keeps memory flat
_PREPARED: dict[str, _PreparedScenario] = {}


def _prepared(item: WorkItem) -> _PreparedScenario:
    prepared = _PREPARED.get(item.fingerprint)
    if prepared is None:
        registry.import_plugins(item.plugins)  # before validation: it looks policies up
        scenario = Scenario.model_validate(item.scenario)
        prepared = _PreparedScenario(scenario, RequestModel(scenario), LedgerFormatter())
        _PREPARED.clear()
        _PREPARED[item.fingerprint] = prepared
    return prepared


def execute(item: WorkItem) -> list[WorkResult]:
    """Run one work item (in whatever process the executor chose) and format its rows."""
    try:
        prepared = _prepared(item)
        # one run's columns at a time: each is formatted, committed and dropped
        results = iter_runs(prepared.scenario, list(item.runs), prepared.model)
        if prepared.scenario.output.keep == "runs":
            return _runs_only(item, prepared, results)
        if not shares_disk(item):
            return [_formatted(item.cell, prepared, r, item.keep) for r in results]
        return _format_and_commit(item, prepared, results)
    except Exception as exc:  # a failed run is recorded, not fatal to the batch
        detail = "".join(traceback.format_exception_only(type(exc), exc)).strip()
        storage = isinstance(exc, OSError) and exc.errno in STORAGE_ERRNOS
        return [
            WorkResult(item.cell, r, None, 0, None, None, None, error=detail, storage=storage)
            for r in item.runs
        ]


def shares_disk(item: WorkItem) -> bool:
    """Whether this process writes into the study's folder itself: a local worker, or
    a remote one that reads the study's token in the folder (the same disk)."""
    if item.folder is None:
        return False
    if item.disk_token is None:
        return True
    try:
        return (Path(item.folder) / PARTS_DIR / DISK_TOKEN_FILE).read_text() == item.disk_token
    except OSError:
        return False


def execute_marked(item: WorkItem, marker: str | None) -> list[WorkResult]:
    """``execute`` with a marker file present while the work item is in progress."""
    if marker is None:
        return execute(item)
    Path(marker).touch()
    result = execute(item)
    Path(marker).unlink(missing_ok=True)
    return result


def _format_and_commit(
    item: WorkItem, prepared: _PreparedScenario, results: Iterable
) -> list[WorkResult]:
    """Format each run and commit its part, in run order.

    A part's write and fsync wait on the disk without holding the GIL, so one
    writer thread commits a run while the next is formatted (at most two parts wait).
    """
    folder = Path(item.folder)
    scenario = prepared.scenario
    if scenario.output.format == "parquet" and scenario.failures.mode == "periodic":
        return _commit_block(item, prepared, results)
    out: list[WorkResult] = []
    with cf.ThreadPoolExecutor(max_workers=1, thread_name_prefix="mission-sim-commit") as writer:
        waiting: collections.deque[cf.Future] = collections.deque()
        for result in results:
            if scenario.output.format == "csv" and result.n_rows > FORMAT_SLICE_ROWS:
                # a long run: its text is written as it is formatted, a slice at a
                # time, never held whole (after the runs before it, in run order)
                out.extend(future.result() for future in waiting)
                waiting.clear()
                out.append(_stream_commit(folder, item, prepared, result))
                continue
            formatted = _formatted(item.cell, prepared, result, item.keep)
            waiting.append(writer.submit(commit_part, folder, formatted, item.fingerprint))
            if len(waiting) > 2:
                out.append(waiting.popleft().result())
        out.extend(future.result() for future in waiting)
    return out


def _stream_commit(folder: Path, item: WorkItem, prepared: _PreparedScenario, result) -> WorkResult:
    """``commit_part`` of a long CSV run whose text goes to its part a slice at a time
    (the same bytes and checksum as ``_formatted``'s whole text)."""
    if result.trace is not None:
        _write_trace(folder, prepared.scenario, result.trace)
        result = dataclasses.replace(result, trace=None)
    run = _formatted(item.cell, prepared, result, (), text=False)
    kept: dict[str, list] = {}
    slices = _text_slices(prepared.formatter, result.columns, result.n_rows, item.keep, kept)
    done = commit_part(folder, run, item.fingerprint, slices)
    if item.keep:
        done = dataclasses.replace(done, kept={k: _joined(v) for k, v in kept.items()})
    return done


def _commit_block(
    item: WorkItem, prepared: _PreparedScenario, results: Iterable
) -> list[WorkResult]:
    """A Parquet study's work item as one file of the dataset folder (``BlockFile``),
    committed once its last run is in (a block's runs finish together).

    The file is written to disk as its row groups are encoded, under a temporary name,
    and hashed on the way (``part_digest`` of the same bytes); the name that holds the
    checksum is given by one rename at the end. Nothing holds the whole file.
    """
    folder = Path(item.folder)
    where = folder / LEDGER_FILE_PARQUET
    results = iter(results)
    first_result = next(results, None)
    if first_result is None:
        return []
    header = header_line(first_result.columns).encode()
    parts = folder / PARTS_DIR
    parts.mkdir(parents=True, exist_ok=True)
    if not (parts / PARTS_HEADER_FILE).exists():
        atomic_write(parts / PARTS_HEADER_FILE, header)
    first = first_result.run
    part = _StagedPart(where, first, part_hash(item.fingerprint, item.cell, first, header))
    done: list[WorkResult] = []
    with part.writing() as sink:
        block = ledger_parquet.BlockFile(sink)
        columns = None
        for result in itertools.chain([first_result], results):
            block.add(result.columns)
            # the names and labels are all that finish needs: a long run's columns
            # themselves are dropped once written
            columns = {k: (v if k == "_labels" else None) for k, v in result.columns.items()}
            if result.trace is not None:
                _write_trace(folder, prepared.scenario, result.trace)
            kept = ledger_parquet.kept(result.columns, item.keep) if item.keep else None
            done.append(
                WorkResult(
                    item.cell,
                    result.run,
                    result.seed,
                    result.n_rows,
                    None,
                    None,
                    None,
                    kept=kept,
                    format="parquet",
                )
            )
        first_result = result = None  # the last run's columns: no longer needed
        block.finish(columns)
    name = part.commit(block.rows, "parquet")
    return [dataclasses.replace(r, written=True, part=name) for r in done]


def _runs_only(item: WorkItem, prepared: _PreparedScenario, results: Iterable) -> list[WorkResult]:
    """``output.keep: runs``: each run's rows of runs.csv (one per policy) as its part,
    summed here from its columns in memory; no per-event text is made at all."""
    folder = Path(item.folder) if shares_disk(item) else None
    out = []
    for result in results:
        trace_csv = None
        if result.trace is not None and folder is not None:
            _write_trace(folder, prepared.scenario, result.trace)
        elif result.trace is not None:
            trace_csv = _trace_text(prepared.scenario, result.trace)
        table = run_table(result.columns)
        done = WorkResult(
            item.cell,
            result.run,
            result.seed,
            len(table),
            table.to_csv(index=False, header=False, lineterminator="\n").encode(),
            ",".join(table.columns) + "\n",
            trace_csv,
        )
        out.append(done if folder is None else commit_part(folder, done, item.fingerprint))
    return out


def run_table(columns: dict) -> Any:
    """One run's rows of a runs-only runs.csv (``analysis.runs.kept_runs``), from its
    columns as the CSV ledger would have held them: floats rounded as its text is
    (``round_significant``), so the sums are those ``runs_table`` gives from the
    ledger of the same study kept with ``output.keep: events``."""
    from analysis.runs import kept_runs, per_run
    from ledger.read import STATS_COLUMNS, frame_from_columns

    labels = columns.get("_labels", {})
    wanted: dict[str, Any] = {}
    for name in STATS_COLUMNS:
        if name not in columns:
            continue
        values = np.asarray(columns[name])
        if name in labels:
            wanted[name] = (values, tuple(labels[name]))
        elif values.dtype.kind == "f":
            wanted[name] = round_significant(values)
        else:
            wanted[name] = values
    frame = frame_from_columns(wanted)
    if len(labels.get(POLICY, ())) > 1:
        # the policies' rows interleaved by event (each policy's still in event order):
        # pandas then sums each (policy, run) as it does in a ledger of several runs,
        # by its compensated group sum; a frame sorted by group is summed by
        # np.add.reduceat instead, which differs in the last bit
        order = np.lexsort((frame[POLICY].cat.codes.to_numpy(), frame[EVENT].to_numpy()))
        frame = frame.iloc[order].reset_index(drop=True)
    return kept_runs(per_run(frame))


def _formatted(
    cell: str,
    prepared: _PreparedScenario,
    result,
    keep: tuple[str, ...] = (),
    text: bool = True,
) -> WorkResult:
    """The run's ``WorkResult``; ``text=False``: without the part's bytes (its rows
    are written a slice at a time, ``_stream_commit``)."""
    scenario = prepared.scenario
    trace_csv = None if result.trace is None else _trace_text(scenario, result.trace)
    kept = None
    format = scenario.output.format
    csv: str | bytes | None = None
    if format == "parquet":
        # no text at all: the part is the run's columns as a Parquet file
        csv = ledger_parquet.part_bytes(result.columns)
        kept = ledger_parquet.kept(result.columns, keep) if keep else None
    elif text:
        csv, kept = _format_in_slices(prepared.formatter, result.columns, result.n_rows, keep)
    return WorkResult(
        cell,
        result.run,
        result.seed,
        result.n_rows,
        csv,
        header_line(result.columns),
        trace_csv,
        kept=kept,
        format=format,
        completions=completion_rows(result.run, result.completions),
    )


#: rows of a run formatted at a time: the formatter's working text takes about 1.7 KB
#: a row, the finished text 0.24 KB; a long run (a million rows) is formatted a slice
#: at a time, so its peak is the slice's, not the run's (a run of the usual size is
#: one slice, so the formatter's reuse of the previous run's columns is kept)
FORMAT_SLICE_ROWS = 1 << 15


def _format_in_slices(
    formatter: LedgerFormatter,
    columns: dict,
    rows: int,
    keep: tuple[str, ...],
    slice_rows: int | None = None,
) -> tuple[bytes, dict | None]:
    """The run's CSV rows (and its ``keep`` columns as read back), formatted a slice of
    rows at a time: CSV rows are independent, so the bytes are those of one call."""
    kept: dict[str, list] = {}
    text = b"".join(_text_slices(formatter, columns, rows, keep, kept, slice_rows))
    return text, ({k: _joined(v) for k, v in kept.items()} if keep else None)


def _text_slices(
    formatter: LedgerFormatter,
    columns: dict,
    rows: int,
    keep: tuple[str, ...],
    kept: dict[str, list],
    slice_rows: int | None = None,
) -> Iterator[bytes]:
    """The run's CSV rows a slice at a time; each slice's ``keep`` columns, as read
    back, are appended to ``kept`` (column -> its slices, ``_joined`` gives the whole)."""
    step = slice_rows or FORMAT_SLICE_ROWS
    for start in range(0, max(rows, 1), step):
        if rows <= step:
            part = columns
        else:
            part = {
                k: v if k.startswith("_") else v[start : start + step] for k, v in columns.items()
            }
        if keep:
            text, values = formatter.rows_and_read_back(part, keep)
            for name, value in values.items():
                kept.setdefault(name, []).append(value)
        else:
            text = formatter.rows_bytes(part)
        yield text


def _trace_text(scenario: Scenario, trace: dict, slice_rows: int | None = None) -> bytes:
    """``trace.csv`` of the traced run (``_trace_slices`` joined)."""
    return b"".join(_trace_slices(scenario, trace, slice_rows))


def _trace_slices(
    scenario: Scenario, trace: dict, slice_rows: int | None = None
) -> Iterator[bytes]:
    """``trace.csv`` of the traced run, a slice of rows at a time (as the ledger's
    rows): pandas' text of a million-row frame took about 1 KB per ledger row."""
    step = slice_rows or FORMAT_SLICE_ROWS
    rows = len(next(iter(trace.values())))
    kinds = tuple(a.kind for a in scenario.actors)
    for start in range(0, max(rows, 1), step):
        part = {k: v[start : start + step] for k, v in trace.items()}
        frame = trace_frame(part, scenario.actor_names, kinds, LOCATIONS)
        text = frame.to_csv(
            index=False, header=start == 0, float_format=FLOAT_FORMAT, lineterminator="\n"
        )
        yield text.encode()


def _write_trace(folder: Path, scenario: Scenario, trace: dict) -> None:
    """``trace.csv`` as ``commit_part`` writes it, a slice at a time (never its whole
    text); the trace's arrays (about 256 bytes per request of four actors) are
    released once written, emptying ``trace``."""
    with ledger_files.atomic_file(folder / TRACE_FILE) as fh:
        for piece in _trace_slices(scenario, trace):
            fh.write(piece)
    trace.clear()


def _joined(values: list):
    """One kept column from its slices: arrays, or (codes, labels) of one labelling."""
    if isinstance(values[0], tuple):
        return (np.concatenate([v[0] for v in values]), values[0][1])
    return np.concatenate(values)


def completion_rows(run: int, completions: tuple | None) -> str | None:
    """The run's lines of ``tasks.csv`` (``COMPLETION_COLUMNS``); None in study mode."""
    if completions is None:
        return None
    return "".join(f"{run},{','.join(map(str, row))}\n" for row in completions)


def commit_part(
    folder: Path, result: WorkResult, fingerprint: str, slices: Iterable[bytes] | None = None
) -> WorkResult:
    """Write one finished run's part (and header, trace) atomically; drop its text.

    The checksum is taken once, of the bytes about to be written; the row count is
    the run's (one line per row), not counted again. ``slices``: the part's bytes a
    piece at a time, instead of ``result.csv`` (hashed and written as they come).
    """
    parts = folder / PARTS_DIR
    parts.mkdir(parents=True, exist_ok=True)
    header = (result.header or "").encode()
    if not (parts / PARTS_HEADER_FILE).exists():
        atomic_write(parts / PARTS_HEADER_FILE, header)
    if result.trace_csv is not None:
        atomic_write(folder / TRACE_FILE, result.trace_csv)
    done = None
    if result.completions is not None:
        # before the ledger part, whose rename commits the run: a committed run always
        # has its completions (a kill in between leaves a stray one, removed on resume)
        lines = result.completions.encode()
        check = part_digest(fingerprint, result.cell, result.run, COMPLETIONS_HEADER, lines)
        done = completion_part_name(result.run, lines.count(b"\n"), check)
        atomic_write(parts / done, lines, durable=False)
    # a Parquet run's part is a file of the dataset folder, where it stays: no join
    where = folder / LEDGER_FILE_PARQUET if result.format == "parquet" else parts
    # no fsync: resume trusts a part only once its checksum verifies, so a part the
    # disk lost or cut short in a power loss is run again; the joined CSV ledger is
    # fsynced, a Parquet dataset's files are not (the record's sha256 vouches for them).
    # Two workers waiting on each part's fsync spent more time there than formatting.
    if slices is None:
        data = result.csv if isinstance(result.csv, bytes) else (result.csv or "").encode()
        digest = part_digest(fingerprint, result.cell, result.run, header, data)
        name = part_name(result.run, result.rows, digest, result.format)
        atomic_write(where / name, data, durable=False)
    else:
        name = _write_slices(where, result, fingerprint, header, slices)
    return dataclasses.replace(
        result,
        csv=None,
        header=None,
        trace_csv=None,
        written=True,
        part=name,
        completions=None,
        completions_part=done,
    )


def _write_slices(
    where: Path, result: WorkResult, fingerprint: str, header: bytes, slices: Iterable[bytes]
) -> str:
    """A part written from its bytes a piece at a time (``_StagedPart``)."""
    part = _StagedPart(where, result.run, part_hash(fingerprint, result.cell, result.run, header))
    with part.writing() as sink:
        for piece in slices:
            sink.write(piece)
    return part.commit(result.rows, result.format)


class _StagedPart:
    """A part written a piece at a time under a temporary name (one that a resume
    removes: ``_clean_stale``) and hashed on the way: its name, which holds the
    checksum (``part_digest``), is known only at the end, so ``commit`` renames the
    whole file to it. On any error the temporary file goes."""

    def __init__(self, where: Path, run: int, digest: Any) -> None:
        self.where, self.run, self.digest = where, run, digest
        self.staging = where / f".run-{run:06d}.{os.getpid()}.{threading.get_ident()}.tmp"

    @contextlib.contextmanager
    def writing(self) -> Iterator[ledger_files.HashingWriter]:
        """A sink whose writes are hashed, then written (no fsync, as for every part:
        the checksum in its name, then the record, vouch for it)."""
        try:
            with ledger_files.atomic_file(self.staging, durable=False) as fh:
                yield ledger_files.HashingWriter(fh, self.digest)
        except BaseException:
            self.staging.unlink(missing_ok=True)
            raise

    def commit(self, rows: int, format: str) -> str:
        """The part renamed to its checksummed name; that name."""
        name = part_name(self.run, rows, self.digest.hexdigest()[:32], format)
        try:
            refuse_link_write(self.where / name)
            os.replace(self.staging, self.where / name)
        except BaseException:
            self.staging.unlink(missing_ok=True)
            raise
        return name
