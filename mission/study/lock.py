"""The folder lock: one process at a time writes a results folder.

An ``flock`` on ``<out>/.lock`` (``LOCK_FILE``), re-entrant within a process and
dropped by the OS when its holder dies, so a killed study resumes without clearing
anything by hand.
"""

from __future__ import annotations

import errno
import os
import threading
from pathlib import Path

from ledger.contract import LOCK_FILE, MANIFEST_FILE
from ledger.links import LinkRefused, link_message, refuse_links_below
from mission.study.errors import StudyError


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

#: 0 where the OS has no O_NOFOLLOW (Windows, where there is no flock either)
_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)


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
    foreign = study and out.is_dir() and not (out / MANIFEST_FILE).exists()
    if foreign and any(child.name != LOCK_FILE for child in out.iterdir()):
        raise StudyError(NOT_A_STUDY.format(out=out, manifest=MANIFEST_FILE))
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
        holder = held_elsewhere(parent) if (parent / MANIFEST_FILE).is_file() else None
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
            # never through a link: a planted .lock would have its target overwritten
            refuse_links_below(out)
            fd = os.open(out / LOCK_FILE, os.O_RDWR | os.O_CREAT | _NOFOLLOW, 0o644)
        except LinkRefused as exc:
            raise StudyError(exc.strerror) from None
        except OSError as exc:
            if exc.errno == errno.ELOOP:
                raise StudyError(link_message(out / LOCK_FILE, out)) from None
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


def held_elsewhere(folder: Path) -> str | None:
    """The PID of another process holding ``folder``'s lock, or None (a probe: a
    shared lock taken and dropped at once)."""
    if not (folder / LOCK_FILE).is_file() or os.path.realpath(folder) in _LOCKS:
        return None
    try:
        import fcntl

        fd = os.open(folder / LOCK_FILE, os.O_RDONLY | _NOFOLLOW)
    except (ImportError, OSError):
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError:
        return os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
    finally:
        os.close(fd)
    return None


def drop_inherited_locks() -> None:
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


NOT_A_STUDY = (
    "{out}: folder is not empty and is not a mission-sim study (no {manifest}); "
    "refusing to delete its contents, even with --force (choose a new or empty --out)"
)
