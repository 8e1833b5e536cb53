"""Files written whole or not at all, and the CSV ledger joined from its run parts."""

from __future__ import annotations

import contextlib
import gzip
import hashlib
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import IO

from ledger.links import refuse_link_write

#: bytes per read when a file is hashed or copied through Python
BLOCK = 1 << 20


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()  # what open() would give; mkstemp alone makes files 0600


@contextlib.contextmanager
def atomic_file(path: Path, durable: bool = True) -> Iterator[IO[bytes]]:
    """A binary file that appears under ``path`` whole, or not at all.

    Written to a temporary file beside ``path`` (a dot name: readers of a Parquet
    dataset folder skip it), flushed to disk (``durable``; without, left to the
    kernel's writeback), then renamed over it; on any error the temporary file is
    removed and ``path`` is untouched.
    """
    path = Path(path)
    refuse_link_write(path)  # nothing written through a link inside a result folder
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        os.chmod(tmp, _FILE_MODE)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write(path: Path, data: bytes | memoryview | str, durable: bool = True) -> None:
    """Write ``path`` so that it either has the new content whole or is untouched.

    ``durable=False``: no fsync. Whole or untouched still holds for a killed process;
    after a power loss or an OS crash the file may be missing, empty or cut short, so
    it is only for files checked before use (a run's part and its checksum).
    """
    with atomic_file(path, durable) as fh:
        fh.write(data.encode() if isinstance(data, str) else data)


def sha256_file(path: Path) -> tuple[str, int]:
    """(hex sha256, size in bytes) of the file at ``path``, read a block at a time."""
    h = hashlib.sha256()
    size = 0
    with open(path, "rb") as fh:
        while chunk := fh.read(BLOCK):
            h.update(chunk)
            size += len(chunk)
    return h.hexdigest(), size


def concatenate(target: Path, header: str, parts: Iterable[Path], compress: bool) -> str:
    """Join the header and run parts, in order, into ``target`` atomically; the
    sha256 of the file written (for its record).

    The bytes are copied in the kernel where it can (``copy_file_range``: a 1.2 GB
    ledger joins in 0.4 s here instead of 5 s through user-space buffers) and hashed
    from the parts, which the page cache holds: SHA-256 with the CPU's instructions
    reads about 1.5 GB/s, so the record costs less than reading the ledger once.
    """
    digest = hashlib.sha256()
    with atomic_file(target) as raw:
        if compress:
            # the record is of the file's bytes, the compressed ones
            sink: IO[bytes] = HashingWriter(raw, digest)
            zipped = gzip.GzipFile(fileobj=sink, mode="wb", compresslevel=6, mtime=0)
            zipped.write(header.encode())
            for part in parts:
                with open(part, "rb") as fh:
                    shutil.copyfileobj(fh, zipped, BLOCK)
            zipped.close()
            return digest.hexdigest()
        raw.write(header.encode())
        digest.update(header.encode())
        for part in parts:
            with open(part, "rb") as fh:
                raw.flush()  # the kernel copy appends at the descriptor's offset
                if _copy_in_kernel(fh, raw):
                    fh.seek(0)
                    while chunk := fh.read(BLOCK):
                        digest.update(chunk)
                    continue
                while chunk := fh.read(BLOCK):
                    digest.update(chunk)
                    raw.write(chunk)
    return digest.hexdigest()


class HashingWriter:
    """A binary sink that hashes what passes through it on its way to ``raw`` (a
    Parquet writer's sink too: it asks where it is, ``tell``)."""

    closed = False

    def __init__(self, raw: IO[bytes], digest: hashlib._Hash) -> None:
        self.raw, self.digest = raw, digest

    def write(self, data: bytes) -> int:
        self.digest.update(data)
        return self.raw.write(data)

    def flush(self) -> None:
        self.raw.flush()

    def tell(self) -> int:
        return self.raw.tell()


def _copy_in_kernel(source: IO[bytes], sink: IO[bytes]) -> bool:
    """Append ``source`` to ``sink`` without passing the bytes through Python.

    Returns False (nothing copied) where ``copy_file_range`` is missing or refused,
    so the caller copies instead.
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
