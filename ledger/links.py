"""Nothing is written through a symbolic link inside a result folder.

git stores symbolic links, so a shared repository or a colleague's unpacked folder
can carry one: a ``.lock``, ``figures/`` or ``parts/`` that points elsewhere would
have the tool overwrite, or fill, whatever it points to. The result folder itself
may be a link (the user chose it with ``--out``); every path below it must be real.

The folder commands (run, analyze, evaluate) refuse a folder holding a link before
they start (``links_below``); every file write checks its own path again at the
moment it writes (``refuse_link_write``), Dask workers' part files included, since
those run in processes that never saw the start-up check.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path

from ledger.contract import MANIFEST_FILE


class LinkRefused(OSError):
    """A write, or a folder, refused because a path in it is a symbolic link."""

    def __init__(self, message: str) -> None:
        super().__init__(errno.ELOOP, message)


def _is_link(path: Path) -> bool:
    try:
        return stat.S_ISLNK(os.lstat(path).st_mode)
    except OSError:
        return False


def link_message(link: Path, root: Path | None) -> str:
    """The refusal of ``link``, naming it and where it points."""
    try:
        target = os.readlink(link)
    except OSError:
        target = "?"
    inside = f" inside the result folder {root}" if root is not None else ""
    return (
        f"{link}: is a symbolic link (to {target}){inside}; nothing is written through "
        "a link there (expected a real file or folder: remove the link, or choose "
        "another --out)"
    )


def links_below(folder: Path, limit: int = 1) -> list[Path]:
    """Up to ``limit`` symbolic links anywhere below ``folder`` (links are not followed)."""
    found: list[Path] = []
    for parent, dirs, files in os.walk(folder, followlinks=False):
        for name in (*dirs, *files):
            path = Path(parent) / name
            if _is_link(path):
                found.append(path)
                if len(found) >= limit:
                    return found
    return found


def refuse_links_below(folder: Path) -> None:
    """Raise ``LinkRefused`` naming the first symbolic link below ``folder``, if any."""
    found = links_below(Path(folder))
    if found:
        raise LinkRefused(link_message(found[0], Path(folder)))


def result_root(path: Path) -> Path | None:
    """The outermost folder above ``path`` (as written, links not resolved) that is a
    study's folder (holds its manifest), or None."""
    absolute = Path(os.path.abspath(path))
    root = None
    for parent in absolute.parents:
        if (parent / MANIFEST_FILE).is_file():
            root = parent
    return root


def refuse_link_write(path: Path) -> None:
    """Raise ``LinkRefused`` if writing ``path`` would go through a symbolic link: the
    file itself, or any folder between its result folder and it.

    Outside a result folder only the file itself is checked (a user's folders may be
    links to wherever they like).
    """
    absolute = Path(os.path.abspath(path))
    root = result_root(absolute)
    below = [absolute]
    if root is not None:
        below = [p for p in (absolute, *absolute.parents) if root in p.parents]
    for candidate in reversed(below):
        if _is_link(candidate):
            raise LinkRefused(link_message(candidate, root))


def leaves_folder(path: Path, base: Path) -> str | None:
    """Why ``path`` (relative to ``base``) resolves outside ``base``, naming the link
    that takes it there; or None when it stays inside."""
    real_base = Path(os.path.realpath(base))
    full = Path(base) / path
    if Path(os.path.realpath(full)).is_relative_to(real_base):
        return None
    walked = Path(base)
    for part in Path(path).parts:
        walked = walked / part
        if _is_link(walked) and not Path(os.path.realpath(walked)).is_relative_to(real_base):
            return (
                f"{Path(path)}: {walked.relative_to(base)} is a symbolic link to "
                f"{os.readlink(walked)}, outside the current folder"
            )
    return f"{Path(path)}: resolves to {os.path.realpath(full)}, outside the current folder"
