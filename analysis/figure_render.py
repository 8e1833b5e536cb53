"""What ``analysis.figure_files.save`` does to a figure to write it with less CPU: the PNG
and the box both files are cropped to from one draw, log tick labels without mathtext,
and no draw for a layout that is already done.

matplotlib's tight box (``bbox_inches="tight"``) measures every artist in a layout pass
of its own before the draw. Here the figure is drawn once on a canvas with room around
it, and the box is where its ink is, plus the usual pad. A log axis labels its ticks in
mathtext (``$\\mathdefault{10^{2}}$``), parsed again at each resolution; the same labels
in Unicode (``10²``) are plain text.
"""

from __future__ import annotations

import re
import struct
import zlib
from collections.abc import Iterator

import matplotlib as mpl
import numpy as np
from matplotlib.artist import Artist
from matplotlib.figure import Figure
from matplotlib.layout_engine import PlaceHolderLayoutEngine
from matplotlib.ticker import Formatter, LogFormatterSciNotation
from matplotlib.transforms import Bbox

#: the PNG's resolution
DPI = 150
#: room around the figure and its freely placed artists (texts, legends) for what hangs
#: on them (an axes' tick labels and titles), in inches
MARGIN = 1.0
#: zlib level of the PNG's rows (unfiltered): 3 gives about the bytes of matplotlib's
#: PNG (Pillow, level 6, every row filtered) in a fifth of the time; 6 saves 10% more
#: bytes for three times the time
PNG_LEVEL = 3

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


def drop_finished_layout(fig: Figure) -> None:
    """Remove what ``fig.tight_layout()`` leaves behind: an engine that lays out nothing,
    yet makes every ``savefig`` draw the whole figure once more first."""
    if isinstance(fig.get_layout_engine(), PlaceHolderLayoutEngine):
        # None means "no engine" only while these are off (as they are by default)
        with mpl.rc_context({"figure.autolayout": False, "figure.constrained_layout.use": False}):
            fig.set_layout_engine(None)


class _Pixels:
    """Where ``savefig(format="rgba")`` writes: the renderer's buffer is kept, not copied."""

    rgba: np.ndarray

    def write(self, data: memoryview) -> int:
        self.rgba = np.asarray(data)  # (rows, columns, 4) bytes
        return self.rgba.nbytes

    def seek(self, offset: int, whence: int = 0) -> int:
        # matplotlib takes only objects with a seek for files; it never calls it here
        raise OSError("not seekable")


def _draw(fig: Figure, canvas: Bbox) -> np.ndarray:
    """``fig`` drawn at ``DPI`` on ``canvas`` (inches, in the figure's coordinates)."""
    pixels = _Pixels()
    fig.savefig(pixels, format="rgba", dpi=DPI, bbox_inches=canvas)
    return pixels.rgba


def _ink(rgba: np.ndarray) -> tuple[int, int, int, int] | None:
    """The rows and columns (top, left, bottom, right; end exclusive) of every pixel not
    of the background (the corner's colour, in the margin); None: nothing drawn."""
    words = rgba.view(np.uint32)[..., 0]  # a pixel's four bytes as one number
    ink = words != words[0, 0]
    rows = np.flatnonzero(ink.any(axis=1))
    if not len(rows):
        return None
    columns = np.flatnonzero(ink.any(axis=0))
    return int(rows[0]), int(columns[0]), int(rows[-1]) + 1, int(columns[-1]) + 1


def png_and_box(fig: Figure, pad: float) -> tuple[np.ndarray, Bbox]:
    """The pixels of ``fig`` at ``DPI`` (rows, columns, RGB; RGBA if not opaque),
    cropped to its ink and ``pad`` inches around it, and that box in inches (for the SVG,
    so that both files show the same).

    One draw, unless some ink reaches the canvas' edge (or there is none): then
    matplotlib's tight box, measured in a layout pass, and a draw on it.
    """
    canvas = _canvas(fig)
    rgba = _draw(fig, canvas)
    rows, columns = rgba.shape[:2]
    ink = _ink(rgba)
    if ink is None or ink[0] == 0 or ink[1] == 0 or ink[2] == rows or ink[3] == columns:
        box = fig.get_tightbbox().padded(pad)
        return _opaque(_draw(fig, box)), box
    margin = round(pad * DPI)
    top, left = max(ink[0] - margin, 0), max(ink[1] - margin, 0)
    bottom, right = min(ink[2] + margin, rows), min(ink[3] + margin, columns)
    box = Bbox.from_extents(
        canvas.x0 + left / DPI,
        canvas.y1 - bottom / DPI,
        canvas.x0 + right / DPI,
        canvas.y1 - top / DPI,
    )
    return _opaque(rgba[top:bottom, left:right]), box


def _canvas(fig: Figure) -> Bbox:
    """Where to draw ``fig`` (inches): the figure, its axes' frames, its texts and legends
    (which may lie anywhere, far from the figure), and ``MARGIN`` around them all.

    What is left out is measured by the drawing: an axes' decorations (tick labels,
    titles) beyond ``MARGIN`` reach the canvas' edge. The rest is drawn within the axes.
    """
    renderer = fig.canvas.get_renderer()
    boxes = [fig.bbox]
    for artist in _placed_freely(fig):
        box = artist.get_window_extent(renderer)
        if np.isfinite(box.extents).all():
            boxes.append(box)
    return Bbox.union(boxes).transformed(fig.dpi_scale_trans.inverted()).padded(MARGIN)


def _placed_freely(fig: Figure) -> Iterator[Artist]:
    """The visible axes, texts (annotations too) and legends of ``fig`` and its axes."""
    for artist in (*fig.texts, *fig.legends):
        if artist.get_visible():
            yield artist
    for ax in fig.axes:
        if not ax.get_visible():
            continue
        yield ax  # its frame
        legend = ax.get_legend()
        for artist in (*ax.texts, *ax.artists, *([legend] if legend is not None else [])):
            if artist.get_visible():
                yield artist


def _opaque(rgba: np.ndarray) -> np.ndarray:
    """RGB if every pixel is opaque (the alpha channel would only cost time and bytes)."""
    return rgba[..., :3] if rgba[..., 3].min() == 255 else rgba


def png_bytes(pixels: np.ndarray) -> bytes:
    """``pixels`` (rows, columns, 3 or 4 bytes) as a PNG at ``DPI``, with the Software
    text matplotlib writes.

    Written here rather than by Pillow, which filters every row (it tries five filters
    and keeps the best): three quarters of its time, for a plot's flat colours a few
    percent of the bytes.
    """
    rows, columns, channels = pixels.shape
    lines = np.zeros((rows, 1 + columns * channels), dtype=np.uint8)  # filter byte 0: none
    lines[:, 1:] = pixels.reshape(rows, -1)
    per_metre = round(DPI / 0.0254)
    software = f"Matplotlib version{mpl.__version__}, https://matplotlib.org/"
    return b"".join(
        [
            b"\x89PNG\r\n\x1a\n",
            # 8 bits a channel, colour type 2 (RGB) or 6 (RGBA), no interlace
            _chunk(
                b"IHDR",
                struct.pack(">IIBBBBB", columns, rows, 8, 2 if channels == 3 else 6, 0, 0, 0),
            ),
            _chunk(b"pHYs", struct.pack(">IIB", per_metre, per_metre, 1)),
            _chunk(b"tEXt", b"Software\0" + software.encode("latin-1")),
            _chunk(b"IDAT", zlib.compress(lines, PNG_LEVEL)),
            _chunk(b"IEND", b""),
        ]
    )


def _chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
