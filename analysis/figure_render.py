"""What ``analysis.figure_files.save`` does to a figure before matplotlib writes it: log
tick labels in Unicode rather than mathtext, and one layout pass for both files.

A log axis labels its ticks in mathtext (``$\\mathdefault{10^{2}}$``), parsed again at
each resolution (the PNG's, the SVG's); the same labels in Unicode (``10²``) are plain
text. Measured on a 100-run mars_sol study: the regret, regret-per-event, paired and
outcome figures take about a quarter less CPU. ``bbox_inches="tight"`` lays the
figure out once per file to measure it; measured once here, the box serves both files
(about a tenth less).
"""

from __future__ import annotations

import re

import matplotlib as mpl
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine
from matplotlib.ticker import Formatter, LogFormatterSciNotation
from matplotlib.transforms import Bbox

_SUPERSCRIPTS = str.maketrans(
    "0123456789-", "\u2070\u00b9\u00b2\u00b3\u2074\u2075\u2076\u2077\u2078\u2079\u207b"
)
_MATH = re.compile(r"\$\\mathdefault\{(.*)\}\$")
_POWER = re.compile(r"\^\{([^}]*)\}")


def plain_label(label: str) -> str:
    """A log tick label of matplotlib's in Unicode: ``$\\mathdefault{-10^{2}}$`` is
    ``−10²``, ``$\\mathdefault{2\\times10^{-3}}$`` is ``2×10⁻³``; other text as it is."""
    whole = _MATH.fullmatch(label)
    if whole is None:
        return label
    text = whole[1].replace(r"\times", "\u00d7")
    text = _POWER.sub(lambda power: power[1].translate(_SUPERSCRIPTS), text)
    return text.replace("-", "\u2212")  # the minus sign mathtext drew


class UnicodeLogFormatter(Formatter):
    """A log axis' formatter whose labels are drawn as plain text (``plain_label``).

    It wraps the axis' own formatter rather than copying its rules: which ticks get a
    label depends on the decades in view, which the wrapped one works out in
    ``set_locs``.
    """

    def __init__(self, inner: LogFormatterSciNotation) -> None:
        self.inner = inner

    def set_axis(self, axis) -> None:
        super().set_axis(axis)
        self.inner.set_axis(axis)

    def set_locs(self, locs) -> None:
        super().set_locs(locs)
        self.inner.set_locs(locs)

    def __call__(self, x: float, pos: int | None = None) -> str:
        return plain_label(self.inner(x, pos))


def plain_log_labels(fig: Figure) -> None:
    """Every log and symlog axis of ``fig`` labels its ticks in Unicode, not mathtext."""
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            if isinstance(axis.get_major_formatter(), LogFormatterSciNotation):
                axis.set_major_formatter(UnicodeLogFormatter(axis.get_major_formatter()))
            if isinstance(axis.get_minor_formatter(), LogFormatterSciNotation):
                axis.set_minor_formatter(UnicodeLogFormatter(axis.get_minor_formatter()))


def tight_box(fig: Figure, pad: float) -> Bbox:
    """What ``bbox_inches="tight"`` would crop ``fig`` to (inches), measured once.

    A layout ``fig.tight_layout()`` has done is dropped first: its placeholder engine
    would make every ``savefig`` lay the figure out again.
    """
    if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
        # None means "no engine" only while these are off ("none" keeps a placeholder)
        with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)
    fig.draw_without_rendering()  # as savefig does: "tight" needs the drawn positions
    return fig.get_tightbbox().padded(pad)
