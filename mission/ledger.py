"""The ledger: column order, CSV formatting, atomic files.

Columns are documented in ``docs/ledger.md``. A run's rows are formatted to CSV
text in the worker that produced them (formatting is the expensive part, so it
runs in parallel); the parent only writes bytes, in run order, so the file is
identical whatever the number of workers.
"""

from __future__ import annotations

import contextlib
import gzip
import io
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

import numpy as np
import pandas as pd

BASE_COLUMNS = (
    "run",
    "seed",
    "policy",
    "event",
    "tick",
    "hours",
    "robot",
    "subtask",
    "actor",
    "location",
    "asleep",
    "probability",
    "benefit",
    "cost",
    "reward",
    "observed_reward",
    "oracle_actor",
    "oracle_reward",
    "regret",
    "cum_regret",
)
FLOAT_FORMAT = "%.10g"


def column_order(columns: dict) -> list[str]:
    """Base columns first, then any extra (context, task-mode) in insertion order."""
    extra = [k for k in columns if k not in BASE_COLUMNS and not k.startswith("_")]
    return [c for c in BASE_COLUMNS if c in columns] + extra


def frame(columns: dict) -> pd.DataFrame:
    """Columnar run output -> DataFrame with names instead of indices."""
    labels = columns.get("_labels", {})
    data = {}
    for name in column_order(columns):
        values = columns[name]
        if name in labels:
            values = pd.Categorical.from_codes(values, categories=list(labels[name]))
        data[name] = values
    return pd.DataFrame(data)


def _strings(name: str, values: np.ndarray, labels: dict) -> list[str]:
    """One column as CSV fields.

    Each distinct value is formatted once and gathered: ticks, contexts, costs and
    labels repeat across rows and policies, and formatting dominates writing.
    Output is identical to pandas' ``to_csv(float_format=FLOAT_FORMAT)``.
    """
    if name in labels:
        return np.asarray(labels[name], dtype=object)[values].tolist()
    if values.dtype == bool:
        return np.where(values, "True", "False").tolist()
    unique, inverse = np.unique(values, return_inverse=True)
    if values.dtype.kind in "iu":
        text = list(map(str, unique.tolist()))
    else:
        text = list(map(_FLOAT_FIELD.format, unique.tolist()))
    return np.asarray(text, dtype=object)[inverse].tolist()


_FLOAT_FIELD = "{:" + FLOAT_FORMAT[1:] + "}"


def format_rows(columns: dict) -> str:
    """The rows of one run as CSV text, without header."""
    labels = columns.get("_labels", {})
    fields = []
    done: dict[str, list[str]] = {}
    for name in column_order(columns):
        values = np.asarray(columns[name])
        if name == "observed_reward" and np.array_equal(values, columns.get("reward")):
            done[name] = done["reward"]  # no observation noise: the same text
        else:
            done[name] = _strings(name, values, labels)
        fields.append(done[name])
    if not fields or not fields[0]:
        return ""
    return "\n".join(map(",".join, zip(*fields, strict=True))) + "\n"


def to_csv_text(columns: dict, header: bool) -> str:
    """Reference formatter through pandas (tests check ``format_rows`` against it)."""
    buffer = io.StringIO()
    frame(columns).to_csv(
        buffer, index=False, header=header, float_format=FLOAT_FORMAT, lineterminator="\n"
    )
    return buffer.getvalue()


def header_line(columns: dict) -> str:
    return ",".join(column_order(columns)) + "\n"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp alone makes files 0600


@contextlib.contextmanager
def _atomic_file(path: Path) -> Iterator[IO[bytes]]:
    """A binary file that appears under ``path`` whole, or not at all.

    Written to a temporary file beside ``path``, flushed to disk, then renamed
    over it; on any error the temporary file is removed and ``path`` is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write(path: Path, data: bytes | str) -> None:
    """Write ``path`` so that it either has the new content whole or is untouched."""
    with _atomic_file(path) as fh:
        fh.write(data.encode() if isinstance(data, str) else data)


def concatenate(target: Path, header: str, parts: Iterable[Path], compress: bool) -> None:
    """Join the header and run parts, in order, into ``target`` atomically."""
    with _atomic_file(target) as raw:
        sink = gzip.GzipFile(fileobj=raw, mode="wb", compresslevel=6, mtime=0) if compress else raw
        sink.write(header.encode())
        for part in parts:
            with open(part, "rb") as fh:
                if compress:
                    shutil.copyfileobj(fh, sink, 1 << 20)
                    continue
                raw.flush()  # the kernel copy appends at the descriptor's offset
                if not _copy_in_kernel(fh, raw):
                    shutil.copyfileobj(fh, raw, 1 << 20)
        if compress:
            sink.close()


def _copy_in_kernel(source: IO[bytes], sink: IO[bytes]) -> bool:
    """Append ``source`` to ``sink`` without passing the bytes through Python.

    ``copy_file_range`` copies inside the kernel: a 1.2 GB ledger joins in 0.4 s
    here instead of 5 s through user-space buffers. Returns False (nothing
    copied) where the call is missing or refused, so the caller copies instead.
    """
    copy = getattr(os, "copy_file_range", None)
    if copy is None:
        return False
    size = os.fstat(source.fileno()).st_size
    done = 0
    try:
        while done < size:
            step = copy(source.fileno(), sink.fileno(), size - done)
            if step == 0:
                break
            done += step
    except OSError:
        if done:
            raise  # part-way: the caller must not append the rest a second time
        return False
    if done < size:
        raise OSError(f"{source.name}: copied {done} of {size} bytes")
    return True


def trace_frame(
    trace: dict, actor_names: tuple[str, ...], kinds: tuple[str, ...], locations
) -> pd.DataFrame:
    df = pd.DataFrame({k: v for k, v in trace.items()})
    actor = np.asarray(trace["actor"])
    df["actor"] = np.asarray(actor_names, dtype=object)[actor]
    df.insert(4, "kind", np.asarray(kinds, dtype=object)[actor])
    df["location"] = np.asarray(locations, dtype=object)[np.asarray(trace["location"])]
    return df
