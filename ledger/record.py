"""``ledger.record.json``: what a cell's finished ledger holds, and the check against it.

The record (format version 2) lists every file of the ledger (the CSV file, or each
file of the Parquet dataset folder) and the side tables beside it (``tasks.csv``,
``trace.csv``, ``failed_runs.csv``), each with its sha256, size and rows, so a ledger
proves itself: ``verify`` refuses, naming the file, a ledger any byte of which changed,
a file that is missing, and a file in the dataset folder that the record does not list
(a reader would take its rows as the study's). Hashing reads each file once: about
1.5 GB/s with the CPU's SHA instructions, less than parsing the ledger costs.

Records of format version 1 (74641ee and before: sizes, run counts and a digest of the
parts' names) are checked as far as they go: the ledger's and ``tasks.csv``'s sizes.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ledger.contract import (
    COMPLETIONS_FILE,
    FAILED_RUNS_FILE,
    LEDGER_FORMAT_VERSION,
    LEDGER_NAMES,
    LEDGER_RECORD_FILE,
    MANIFEST_FILE,
    RUNS_FILE,
    TRACE_FILE,
    is_parquet,
    ledger_in,
    parse_part_name,
)
from ledger.files import atomic_write, sha256_file

#: the side tables a record lists when they are beside the ledger
SIDE_TABLES = (COMPLETIONS_FILE, TRACE_FILE, FAILED_RUNS_FILE)


class RecordError(Exception):
    """A ledger that does not match its record (or has none): refused, naming the file.

    ``runs``: the runs whose rows the file holds (None: all of them, a single CSV or
    a side table), for ``resume`` to say what it must run again.
    """

    def __init__(self, path: Path, why: str, runs: tuple[int, ...] | None = None) -> None:
        super().__init__(f"{path}: {why}")
        self.path, self.why, self.runs = path, why, runs


@dataclass
class Verified:
    """What ``verify`` found: the record's format version and what it could not check."""

    version: int
    record: dict[str, Any] = field(default_factory=dict)
    #: said once to the user when not None: an old record, or no record at all
    note: str | None = None


def file_entry(folder: Path, path: Path, rows: int | None) -> dict[str, Any]:
    """One file's line of the record: its path under ``folder``, sha256, size, rows."""
    digest, size = sha256_file(path)
    return {
        "path": path.relative_to(folder).as_posix(),
        "sha256": digest,
        "bytes": size,
        "rows": rows,
    }


def _lines(path: Path) -> int:
    """Data rows of a small CSV side table (its lines less the header)."""
    with open(path, "rb") as fh:
        return max(sum(chunk.count(b"\n") for chunk in iter(lambda: fh.read(1 << 20), b"")) - 1, 0)


def write_record(
    folder: Path,
    ledger: Path,
    runs: int,
    joined: int,
    missing: list[int],
    rows: int,
    files: list[dict[str, Any]],
    side: tuple[str, ...] = SIDE_TABLES,
    stopped: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``folder``'s record of ``ledger`` (``files``: its files' entries, the CSV's
    or the dataset's, already made), adding those of the ``side`` tables beside it;
    the record. ``stopped``: a ledger that ``stop:`` ended early holds the first
    ``runs`` runs of ``stopped["asked"]``, for ``stopped["stopped"]`` (the reason)."""
    entries = list(files)
    for name in side:
        if (folder / name).is_file():
            entries.append(file_entry(folder, folder / name, _lines(folder / name)))
    record = {
        "format_version": LEDGER_FORMAT_VERSION,
        "ledger": ledger.name,
        "runs": runs,
        "joined": joined,
        "missing": missing,
        "rows": rows,
        "bytes": sum(e["bytes"] for e in files),
        "files": entries,
        **(stopped or {}),
    }
    atomic_write(folder / LEDGER_RECORD_FILE, json.dumps(record, indent=1) + "\n")
    return record


def read_record(folder: Path) -> dict[str, Any] | None:
    """``folder``'s record, or None when it has none; RecordError when unreadable."""
    path = folder / LEDGER_RECORD_FILE
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise RecordError(path, f"not a readable record ({exc})") from None
    if not isinstance(record, dict):
        raise RecordError(path, "not a record (expected a JSON object)")
    return record


def is_study_folder(folder: Path) -> bool:
    """Written by mission-sim: a record, or a study's manifest in the folder or, for a
    sweep's cell, in the folder above it. (A resolved scenario alone does not make one:
    hand-made folders beside another tool's ledger hold one to say what to expect.)"""
    folder = Path(folder)
    return (folder / LEDGER_RECORD_FILE).is_file() or any(
        (f / MANIFEST_FILE).is_file() for f in (folder, folder.parent)
    )


def _runs_of(name: str) -> tuple[int, ...] | None:
    parsed = parse_part_name(name)
    return None if parsed is None else (parsed[0],)


def problems(folder: Path, quick: bool = False) -> list[RecordError]:
    """Every way ``folder``'s ledger and side tables differ from its record (empty: they
    match). ``quick``: sizes and names only, no hashing (is a study finished?)."""
    record = read_record(folder)
    if record is None:
        ledger = ledger_in(folder) or folder / LEDGER_NAMES[0]
        return [RecordError(ledger, f"has no record ({LEDGER_RECORD_FILE} is missing beside it)")]
    version = record.get("format_version", 1)
    if version == 1:
        return _problems_v1(folder, record)
    if version != LEDGER_FORMAT_VERSION or not isinstance(record.get("files"), list):
        return [
            RecordError(
                folder / LEDGER_RECORD_FILE,
                f"format version {version!r} (this mission-sim reads 1 and {LEDGER_FORMAT_VERSION})",
            )
        ]
    found: list[RecordError] = []
    listed = set()
    for entry in record["files"]:
        try:
            path = folder / entry["path"]
            want_sha, want_size = entry["sha256"], entry["bytes"]
        except (KeyError, TypeError):
            return [
                RecordError(
                    folder / LEDGER_RECORD_FILE,
                    f"a file entry without path, sha256 or bytes: {entry!r}",
                )
            ]
        listed.add(path.name if path.parent != folder else entry["path"])
        runs = None
        if path.parent != folder:  # a dataset file: the runs it holds
            runs = (
                tuple(entry["runs"]) if isinstance(entry.get("runs"), list) else _runs_of(path.name)
            )
        if not path.is_file():
            found.append(RecordError(path, "is missing (the record lists it)", runs))
            continue
        size = path.stat().st_size
        if size != want_size:
            found.append(RecordError(path, f"is {size} bytes, its record says {want_size}", runs))
            continue
        if not quick and sha256_file(path)[0] != want_sha:
            found.append(
                RecordError(
                    path, "does not match its record (sha256 differs: the file was changed)", runs
                )
            )
    ledger = folder / str(record.get("ledger", ""))
    if ledger.is_dir():
        for path in sorted(ledger.iterdir()):
            if not path.name.startswith((".", "_")) and path.name not in listed:
                found.append(
                    RecordError(
                        path,
                        "is not in the ledger's record (a file added to the dataset)",
                        _runs_of(path.name),
                    )
                )
    return found


def _problems_v1(folder: Path, record: dict[str, Any]) -> list[RecordError]:
    """A format-version-1 record: sizes of the ledger and of ``tasks.csv``."""
    ledger = folder / str(record.get("ledger", ""))
    if not ledger.is_file():
        return [RecordError(ledger, "is missing (its record names it)")]
    found = []
    size = record.get("bytes")
    if ledger.stat().st_size != size:
        found.append(
            RecordError(ledger, f"is {ledger.stat().st_size} bytes, its record says {size}")
        )
    tasks = record.get("completions_bytes")
    if tasks is not None:
        path = folder / COMPLETIONS_FILE
        if not path.is_file():
            found.append(RecordError(path, "is missing (the record lists its size)"))
        elif path.stat().st_size != tasks:
            found.append(
                RecordError(path, f"is {path.stat().st_size} bytes, its record says {tasks}")
            )
    return found


def verify(path: Path) -> Verified:
    """Check the ledger at ``path`` (a study or cell folder, or a ledger in one) against
    its record before it is read; raise ``RecordError`` naming the first file that
    differs. A bare ledger, with no mission-sim folder around it (another tool's),
    passes with a ``note`` that it is unverified."""
    path = Path(path)
    ledger_named = path.name in LEDGER_NAMES or is_parquet(path)
    folder = path.parent if ledger_named else path
    if not is_study_folder(folder):
        return Verified(0, note=f"{path}: no mission-sim record beside it: read unverified")
    found = problems(folder)
    if found:
        raise found[0]
    record = read_record(folder) or {}
    version = record.get("format_version", 1)
    note = None
    if version == 1:
        note = (
            f"{folder / LEDGER_RECORD_FILE}: format version 1 (written before checksums): "
            "only the files' sizes were checked"
        )
    return Verified(version, record, note)


#: (folder, the record's and the ledger's size and mtime) -> its verification: a ledger
#: read twice in one process (digest, then outcomes) is hashed once
_CHECKED: dict[tuple, Verified] = {}


def verify_once(path: Path) -> Verified:
    """``verify``, remembered while the files stay as they were; its note, if any, is
    logged once (the ``mission-sim`` logger: one line on stderr when nothing else is
    configured)."""
    key = _key(path)
    if key not in _CHECKED:
        verified = verify(path)
        if verified.note is not None:
            import logging

            logging.getLogger("mission-sim").warning(verified.note)
        _CHECKED[key] = verified
    return _CHECKED[key]


def remember_verified(folder: Path) -> None:
    """Count ``folder``'s ledger as verified in this process, as its files stand now:
    for the study that just wrote it, whose record was made from the very bytes it
    wrote (the CSV hashed as it was joined, each Parquet file as it was listed), so
    that its own analysis does not hash a 1.2 GB ledger a second time."""
    record = read_record(Path(folder)) or {}
    _CHECKED[_key(Path(folder))] = Verified(record.get("format_version", 1), record)


def _key(path: Path) -> tuple:
    """What ``verify_once`` remembers a verification by: the folder, and the size and
    modification time of the record and of every file it may list."""
    path = Path(path)
    folder = path.parent if (path.name in LEDGER_NAMES or is_parquet(path)) else path
    key_files = [folder / LEDGER_RECORD_FILE, *(folder / n for n in LEDGER_NAMES)]
    if not any(f.exists() for f in key_files[1:]):
        # a runs-only folder (``output.keep: runs``): runs.csv is its ledger (beside a
        # per-event ledger it is the analysis' output, rewritten after the check)
        key_files.append(folder / RUNS_FILE)
    for dataset in [f for f in key_files if f.is_dir()]:
        key_files += sorted(dataset.iterdir())  # a file edited in place leaves the folder's
    key_files += [folder / n for n in SIDE_TABLES]
    return (str(folder.resolve()), *(_stamp(p) for p in key_files))


def _stamp(path: Path) -> tuple[int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_size, st.st_mtime_ns
