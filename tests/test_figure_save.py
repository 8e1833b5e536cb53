"""How ``analysis.figure_files.save`` writes a figure (matplotlib's ``savefig``): both
files hold the same box, everything drawn (legends and texts far outside the axes too)
and a pad around it, measured in one layout pass; the same bytes for the same figure."""

from __future__ import annotations

import re
from pathlib import Path

import matplotlib.pyplot as plt
import numpy as np
import pytest
from matplotlib.figure import Figure
from PIL import Image

from analysis.figure_files import DPI, save

PAD = round(plt.rcParams["savefig.pad_inches"] * DPI)


def _svg_pixels(path: Path) -> tuple[int, int]:
    """The SVG's width and height (points) in PNG pixels."""
    head = path.read_text()[:2000]
    width, height = (
        float(re.search(rf'{key}="([\d.]+)pt"', head)[1]) for key in ("width", "height")
    )
    return round(width * DPI / 72), round(height * DPI / 72)


def _ink_margins(png: Path) -> tuple[int, int, int, int]:
    """Blank rows and columns of the PNG at its top, left, bottom and right."""
    pixels = np.asarray(Image.open(png).convert("RGB"))
    ink = (pixels != 255).any(axis=2)
    rows, columns = np.flatnonzero(ink.any(axis=1)), np.flatnonzero(ink.any(axis=0))
    return (
        int(rows[0]),
        int(columns[0]),
        ink.shape[0] - 1 - int(rows[-1]),
        ink.shape[1] - 1 - int(columns[-1]),
    )


@pytest.mark.slow
def test_both_files_hold_a_legend_outside_the_axes_with_the_pad_around(tmp_path):
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1], label="a label long enough to reach past the figure's right edge")
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0))
    tight = fig.get_tightbbox()
    png, svg = save(fig, tmp_path, "outside")
    width, height = Image.open(png).size
    # the box is not whole pixels: the PNG rounds it down
    assert all(0 <= s - p <= 1 for s, p in zip(_svg_pixels(svg), (width, height), strict=True))
    # nothing cut at an edge, and about the pad around the ink (matplotlib's tight box
    # leaves out the half of a frame's line width that lies outside it, and includes
    # the blank below a text's baseline)
    assert all(0.5 * PAD <= m <= 1.5 * PAD for m in _ink_margins(png)), _ink_margins(png)
    # the ink box is the tight box, but for the blank of some text boxes
    assert abs(width - 2 * PAD - tight.width * DPI) < 0.1 * DPI
    assert width > 4.5 * DPI  # the legend, not just the 4-inch figure


@pytest.mark.parametrize("where", ["text", "legend", "tick labels"])
def test_what_lies_far_outside_the_figure_is_in_the_files(tmp_path, where):
    """A text or legend anywhere sizes the canvas; long tick labels reach its edge and
    the figure is measured instead."""
    fig, ax = plt.subplots(figsize=(4, 3))
    ax.plot([0, 1])
    if where == "text":
        fig.text(-0.9, 0.5, "far to the left")
    elif where == "legend":
        ax.legend(["far to the right"], loc="center", bbox_to_anchor=(3, 0.5))
    else:
        ax.set_yticks([0, 1], ["a tick label far longer than the room left of the axes", "b"])
    tight = fig.get_tightbbox().padded(plt.rcParams["savefig.pad_inches"])
    png, svg = save(fig, tmp_path, where)
    width, height = Image.open(png).size
    # measured (tick labels), the box is not whole pixels: the PNG rounds it down
    assert all(0 <= s - p <= 1 for s, p in zip(_svg_pixels(svg), (width, height), strict=True))
    assert abs(width - tight.width * DPI) < 0.1 * DPI
    assert abs(height - tight.height * DPI) < 0.1 * DPI


def test_a_blank_figure_is_its_own_area_and_the_pad(tmp_path):
    png, svg = save(plt.figure(figsize=(2, 1)), tmp_path, "blank")
    assert Image.open(png).size == (2 * DPI + 2 * PAD, DPI + 2 * PAD)
    assert _svg_pixels(svg) == Image.open(png).size


def test_a_transparent_figure_keeps_its_alpha(tmp_path):
    fig, ax = plt.subplots(figsize=(3, 2))
    ax.plot([0, 1])
    fig.patch.set_alpha(0)
    png, _ = save(fig, tmp_path, "clear")
    image = Image.open(png)
    assert image.mode == "RGBA"
    assert image.getpixel((0, 0))[3] == 0


def test_a_figure_laid_out_already_is_measured_once_for_both_files(tmp_path, monkeypatch):
    draws = []
    draw = Figure.draw

    def counted(self, renderer):
        draws.append(renderer)
        return draw(self, renderer)

    monkeypatch.setattr(Figure, "draw", counted)
    fig, axes = plt.subplots(1, 2)
    for ax in axes:
        ax.set_ylabel("a label tight_layout makes room for")
    fig.tight_layout()
    png, _ = save(fig, tmp_path, "laid_out")
    # one layout pass for both files (not one before each), then the PNG's and the SVG's
    assert len(draws) == 3
    assert round(Image.open(png).info["dpi"][0]) == DPI


def test_the_same_figure_gives_the_same_bytes(tmp_path):
    def draw(folder: Path) -> list[bytes]:
        fig, ax = plt.subplots(figsize=(4, 3))
        ax.plot([0, 1, 10, 100], label="x")
        ax.set_yscale("symlog")
        ax.legend(loc="upper left", bbox_to_anchor=(1.0, 1.0))
        return [p.read_bytes() for p in save(fig, folder, "same")]

    assert draw(tmp_path / "a") == draw(tmp_path / "b")


def test_staged_figures_move_into_figures_whole_and_the_staging_folder_goes(tmp_path):
    from analysis.figure_files import STAGING_DIR, clear_staging, publish_staged

    (tmp_path / STAGING_DIR).mkdir()
    (tmp_path / STAGING_DIR / "left_by_a_stopped_study.png").write_bytes(b"old")
    staging = clear_staging(tmp_path)  # what a stopped study left is dropped
    assert not staging.exists()
    fig = Figure(figsize=(2, 1))
    fig.add_subplot().plot([0, 1], [1, 0])
    staged = save(fig, staging, "line")
    (tmp_path / "figures").mkdir()
    (tmp_path / "figures" / "line.png").write_bytes(b"a previous study's")
    published = publish_staged(staged, staging, tmp_path / "figures")
    assert published == [tmp_path / "figures" / "line.png", tmp_path / "figures" / "line.svg"]
    assert published[0].read_bytes().startswith(b"\x89PNG")  # replaced by the new one
    assert not staging.exists()


def test_a_staging_folder_that_is_a_link_is_refused_not_emptied(tmp_path):
    from analysis.figure_files import STAGING_DIR, clear_staging
    from ledger.contract import MANIFEST_FILE
    from ledger.links import LinkRefused

    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "precious.txt").write_text("keep me")
    folder = tmp_path / "study"
    folder.mkdir()
    (folder / MANIFEST_FILE).write_text("{}")  # a result folder: links below it refused
    (folder / STAGING_DIR).symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(LinkRefused, match=STAGING_DIR):
        clear_staging(folder)
    assert (elsewhere / "precious.txt").read_text() == "keep me"
