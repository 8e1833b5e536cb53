"""Writing a figure to disk: one place for every figure of the analysis (the study's,
the paired and compare figures, OPE's), so that all of them are reproducible files."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only; never a window

import matplotlib.pyplot as plt  # noqa: E402


def save(fig: plt.Figure, out_dir: Path, name: str) -> list[Path]:
    """The figure as ``name``.png and ``name``.svg in ``out_dir``; closes it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{name}.png", out_dir / f"{name}.svg"]
    # the tight box is measured once (a full draw) and used for both files
    box = fig.get_tightbbox().padded(plt.rcParams["savefig.pad_inches"])
    try:
        _write(fig, paths[0], dpi=150, bbox_inches=box)
        # no date and fixed element ids: the same ledger gives the same bytes, so
        # figures can be compared (and kept under version control) like the ledger
        with plt.rc_context({"svg.hashsalt": name}):
            _write(fig, paths[1], bbox_inches=box, metadata={"Date": None})
    finally:
        plt.close(fig)
    return paths


def _write(fig: plt.Figure, final: Path, **options) -> None:
    """Written beside and renamed: a reader (the report, a browser) never sees half a figure."""
    fd, tmp = tempfile.mkstemp(dir=final.parent, prefix=f".{final.stem}.", suffix=final.suffix)
    os.close(fd)
    try:
        fig.savefig(tmp, **options)
        os.replace(tmp, final)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
