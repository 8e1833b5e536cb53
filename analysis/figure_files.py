"""Writing a figure to disk: one place for every figure of the analysis (the study's,
the paired and compare figures, OPE's), so that all of them are reproducible files;
and where figures are drawn: one after the other here, or in worker processes while
the caller goes on (``Drawer``).

The figures of a study are independent of each other and of the printed report, and
once the runs are done a machine's other cores would sit idle while one process draws
them all (most of the analysis' time). ``Drawer(workers)`` hands each figure to a
process pool instead; ``paths`` waits for them and lists their files in the order they
were asked for, so the result is the same list, and the same bytes, either way.

The workers come from a forkserver that imports the drawing modules once, before any
worker exists: forking the caller instead would copy a process whose threads (the
ledger joiner, rich's console) may hold locks, and spawning would import matplotlib in
every worker. Nothing here imports matplotlib: the statistics import this module too.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
import tempfile
import threading
from collections.abc import Callable
from concurrent.futures import Future, ProcessPoolExecutor
from multiprocessing import forkserver
from pathlib import Path
from types import TracebackType
from typing import TYPE_CHECKING

from ledger.links import refuse_link_write

if TYPE_CHECKING:
    from matplotlib.figure import Figure

#: what the forkserver imports before forking workers: the drawing modules, and the
#: main script (as multiprocessing does by default), which every worker would
#: otherwise import again to unpickle what it may define
_PRELOAD = [
    "__main__",
    "analysis.figures.outcomes",
    "analysis.figures.regimes",
    "analysis.figures.regret",
    "analysis.figures.sweep",
    "analysis.figures.trace",
]
#: the PNG's resolution
DPI = 150
#: at most this many workers: a study has about ten figures, and a worker holds
#: matplotlib and a figure's tables (about 150 MB)
MAX_WORKERS = 4


def save(fig: Figure, out_dir: Path, name: str) -> list[Path]:
    """The figure as ``name``.png and ``name``.svg in ``out_dir``, both cropped to its
    tight box; closes it.

    The box is measured once for both files, as ``bbox_inches="tight"`` measures it
    for each: one layout pass instead of two (the placeholder engine that
    ``fig.tight_layout()`` leaves would make every ``savefig`` lay the figure out
    again). Measured on a 100-run mars_sol study: a seventh less CPU for its figures.
    """
    # imported here, not above (see the module's docstring); whoever made ``fig`` has
    # imported matplotlib already
    import matplotlib

    matplotlib.use("Agg")  # files only; never a window
    import matplotlib.pyplot as plt
    from matplotlib.layout_engine import PlaceHolderLayoutEngine

    refuse_link_write(out_dir)  # nothing written through a link inside a result folder
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.svg"]
    try:
        if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
            # None is "no engine" only while these are off ("none" keeps a placeholder)
            off = {"figure.autolayout": False, "figure.constrained_layout.use": False}
            with plt.rc_context(off):
                fig.set_layout_engine(None)
        fig.draw_without_rendering()  # as savefig does: the box needs the drawn positions
        box = fig.get_tightbbox().padded(plt.rcParams["savefig.pad_inches"])
        _write(fig, paths[0], dpi=DPI, bbox_inches=box)
        # no date and fixed element ids: the same ledger gives the same bytes, so
        # figures can be compared (and kept under version control) like the ledger
        with plt.rc_context({"svg.hashsalt": name}):
            _write(fig, paths[1], bbox_inches=box, metadata={"Date": None})
    finally:
        plt.close(fig)
    return paths


def _write(fig: Figure, final: Path, **options) -> None:
    """``fig.savefig(**options)`` to ``final`` (``_replace``)."""
    _replace(final, lambda tmp: fig.savefig(tmp, **options))


def _replace(final: Path, write: Callable[[str], None]) -> None:
    """``write(path)`` beside ``final``, then renamed: a reader (the report, a browser)
    never sees half a file."""
    refuse_link_write(final)
    fd, tmp = tempfile.mkstemp(dir=final.parent, prefix=f".{final.stem}.", suffix=final.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.replace(tmp, final)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


#: where a study's figures are drawn while its ledger is still being joined: a hidden
#: folder beside ``figures/``, whose files move into ``figures/`` once the ledger is
#: whole (``publish_staged``), so that no figure is ever published before its ledger
STAGING_DIR = ".figures.staged"


def clear_staging(folder: Path) -> Path:
    """``folder``'s staging folder, emptied (what a stopped study left there is dropped)."""
    staging = Path(folder) / STAGING_DIR
    refuse_link_write(staging)  # never empty a folder a link points to
    if staging.is_dir():
        for leftover in staging.iterdir():
            refuse_link_write(leftover)
            leftover.unlink()
        staging.rmdir()
    return staging


def publish_staged(staged: list[Path], staging: Path, out_dir: Path) -> list[Path]:
    """Move the ``staged`` files from ``staging`` into ``out_dir`` (each renamed whole,
    so a reader sees the old file or the new one) and drop ``staging``; the files'
    new paths, in the same order."""
    refuse_link_write(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    published = []
    for path in staged:
        final = out_dir / Path(path).relative_to(staging)
        refuse_link_write(final)
        os.replace(path, final)
        published.append(final)
    clear_staging(staging.parent)
    return published


def usable_cores() -> int:
    """Cores this process may run on (a container's or taskset's limit, not the machine's)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def start_server() -> None:
    """Start the workers' forkserver now, where ``parallel_drawer`` will draw in workers,
    so that its imports overlap what the caller does before the first figure; a
    ``Drawer`` made later uses the server that runs (once per process)."""
    if _worker_count() and "forkserver" in multiprocessing.get_all_start_methods():
        _started()


class Drawer:
    """Draws figures now (``workers=0``) or in ``workers`` processes; ``paths`` collects them.

    A figure is a drawing function (defined at a module's top level, so that a worker
    gets it by reference) and its keyword arguments (which must pickle: frames,
    dataclasses, paths); it returns the paths it wrote. The workers' forkserver imports the caller's main script, as ``multiprocessing``
    does: a script that draws in workers needs an ``if __name__ == "__main__":`` guard.
    """

    def __init__(self, workers: int = 0) -> None:
        self._done: list[Future | list[Path]] = []
        self._pool: ProcessPoolExecutor | None = None
        self._workers = workers if "forkserver" in multiprocessing.get_all_start_methods() else 0
        # the server started now, without waiting for it: its imports (seconds) overlap
        # what the caller does before the first figure (the runs, the digest). The pool
        # and its thread come with the first figure, so that a caller forking
        # processes meanwhile (the study's workers) has no thread more.
        if self._workers and not _started():
            self._workers = 0

    def draw(self, figure: Callable[..., list[Path]], **kwargs) -> None:
        """Draw one figure: now, or queued for a worker (its errors raise in ``paths``)."""
        if not self._workers:
            self._done.append(figure(**kwargs))
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                self._workers,
                mp_context=multiprocessing.get_context("forkserver"),
                initializer=_ignore_sigint,
            )
        self._done.append(self._pool.submit(figure, **kwargs))

    def paths(self) -> list[Path]:
        """The files of every figure drawn so far, in the order they were asked for."""
        asked, self._done = self._done, []
        out: list[Path] = []
        for done in asked:
            out += done.result() if isinstance(done, Future) else done
        return out

    def close(self) -> None:
        """Stop the workers; figures not yet started are dropped (after an error, Ctrl-C)."""
        self._done = []
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None

    def __enter__(self) -> Drawer:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.close()


def parallel_drawer() -> Drawer:
    """A ``Drawer`` with a worker per usable core (up to ``MAX_WORKERS``); one that draws
    in this process on a single core, where workers would only add their start."""
    return Drawer(_worker_count())


def _worker_count() -> int:
    cores = usable_cores()
    return min(cores, MAX_WORKERS) if cores > 1 else 0


def _started() -> bool:
    """The workers' forkserver, with the drawing modules preloaded, running (started
    now or before); False where it cannot start (no writable temporary folder for its
    socket, the user's process limit reached): the figures are then drawn in this
    process instead, as on one core."""
    forkserver.set_forkserver_preload(_PRELOAD)
    try:
        _start_forkserver()
    except OSError:
        return False
    return True


def _start_forkserver() -> None:
    """``forkserver.ensure_running`` with Ctrl-C ignored meanwhile: a terminal sends
    SIGINT to the whole process group, the caller handles it, and the forkserver (busy
    importing for seconds) would print a KeyboardInterrupt traceback. A Python started
    with SIGINT ignored keeps it ignored, and so do the workers forked from it."""
    handler = signal.getsignal(signal.SIGINT)
    # only the main thread may change handlers; None: set outside Python, not restorable
    ignoring = handler is not None and threading.current_thread() is threading.main_thread()
    if ignoring:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        forkserver.ensure_running()
    finally:
        if ignoring:
            signal.signal(signal.SIGINT, handler)


def _ignore_sigint() -> None:
    # Ctrl-C reaches the whole process group: the caller handles it and closes the pool
    # (for a forkserver started outside the main thread, which could not ignore it)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
