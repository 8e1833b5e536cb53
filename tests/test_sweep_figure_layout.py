"""What a reader of the sweep figures in docs/figures/ would flag: a ratio label on the
reference line, a CI bound that vanishes off a log axis, a narrow ratio range with one
labelled tick, cells told apart by 15 shades of one colour, coinciding curves, and
layout warnings with many cells."""

from __future__ import annotations

import warnings

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest

from analysis.figures import sweep
from analysis.figures.sweep import cell_styles, ratio_ticks

REF = "informed_static"
POL = "linucb_hybrid"


@pytest.fixture
def kept(monkeypatch):
    """The figure a sweep function draws, kept open instead of saved and closed."""
    seen: dict[str, plt.Figure] = {}

    def keep(fig, out_dir, name):
        seen[name] = fig
        return []

    monkeypatch.setattr(sweep, "save", keep)
    yield seen
    for fig in seen.values():
        plt.close(fig)


def _cells(ratios, lows, highs) -> pd.DataFrame:
    n = len(ratios)
    return pd.DataFrame(
        {
            "cell": [f"c{i}" for i in range(n)],
            "humans.proficiency_cap": list(range(2, 2 + n)),
            "crossover": np.full(n, np.nan),
            "ratio": ratios,
            "ratio_lo": lows,
            "ratio_hi": highs,
        }
    )


@pytest.mark.slow
def test_ratio_labels_keep_off_the_reference_line(tmp_path, kept):
    # ratios that print as 1.00 (or nearly), on both sides of the line, and far from it
    ratios = [1.0, 0.999, 1.004, 0.98, 0.5, 2.0]
    cells = _cells(ratios, [r * 0.9 for r in ratios], [r * 1.1 for r in ratios])
    sweep.relative_regret(cells, tmp_path, POL, REF)
    fig = kept["relative_regret"]
    ax = fig.axes[0]
    fig.canvas.draw()
    line_y = ax.transData.transform((0, 1.0))[1]
    labels = [t for t in ax.texts if t.get_text() not in ("",)]
    assert sorted(t.get_text() for t in labels) == sorted(f"{r:.2f}" for r in ratios)
    for text in labels:
        box = text.get_window_extent()
        assert not (box.y0 < line_y < box.y1), f"{text.get_text()} sits on the line"


def test_a_bound_at_or_below_zero_runs_to_the_bottom_of_the_axis(tmp_path, kept):
    # two runs give the delta-method interval a negative lower end: the bar must still
    # show that the interval is open downwards
    cells = _cells([3.0, 0.4], [-2.0, 0.3], [8.0, 0.5])
    sweep.relative_regret(cells, tmp_path, POL, REF)
    ax = kept["relative_regret"].axes[0]
    bottom = ax.get_ylim()[0]
    marks = [line for line in ax.get_lines() if line.get_label() == "lower bound at or below 0"]
    assert len(marks) == 1
    np.testing.assert_allclose(marks[0].get_xdata(), [0])
    np.testing.assert_allclose(marks[0].get_ydata(), [bottom])
    # the error bar of cell 0 spans from the bottom to its upper bound
    spans = [
        seg
        for coll in ax.collections
        for seg in coll.get_segments()
        if len(seg) == 2 and np.isclose(seg[0][0], 0) and np.isclose(seg[1][0], 0)
    ]
    assert any(np.isclose(min(s[0][1], s[1][1]), bottom) for s in spans)
    assert any(np.isclose(max(s[0][1], s[1][1]), 8.0) for s in spans)


def test_ratio_ticks_label_a_narrow_range_densely_and_a_wide_one_1_2_5():
    # 0.2 to 1.25: 1-2-5 would label only 0.2, 0.5 and 1
    assert ratio_ticks(0.2, 1.25) == [0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0]
    assert ratio_ticks(0.1, 300) == [0.1, 0.2, 0.5, 1, 2, 5, 10, 20, 50, 100, 200]


def test_two_field_grid_cells_get_a_colour_per_first_field_and_a_style_per_second():
    cells = pd.DataFrame(
        {
            "cell": [f"c{i}" for i in range(6)],
            "humans": ["a", "a", "a", "b", "b", "b"],
            "context.actor": ["x", "y", "z"] * 2,
        }
    )
    styles = cell_styles(cells, 6)
    colours = [c for c, _ in styles]
    lines = [s for _, s in styles]
    assert colours[0] == colours[1] == colours[2] != colours[3] == colours[4] == colours[5]
    assert lines[:3] == lines[3:] and len(set(lines[:3])) == 3
    assert len(set(styles)) == 6
    # one field (or no table): a shade per cell
    one = cell_styles(cells[["cell", "humans"]], 6)
    assert all(s == "-" for _, s in one)
    assert len(cell_styles(None, 4)) == 4


def _curve(scale: float, policies=(POL, REF)) -> pd.DataFrame:
    events = np.arange(200)
    return pd.concat(
        [
            pd.DataFrame(
                {
                    "policy": p,
                    "event": events,
                    "cum_regret_mean": scale * (i + 1) * np.sqrt(events),
                }
            )
            for i, p in enumerate(policies)
        ],
        ignore_index=True,
    )


def test_many_cells_overlay_without_layout_warnings_and_coinciding_curves_are_said(tmp_path, kept):
    n = 15
    cells = pd.DataFrame(
        {
            "cell": [f"c{i}" for i in range(n)],
            "humans": [f"proficiency_step={i // 3}, a long mapping label" for i in range(n)],
            "context.actor": ["base", "+proficiency", "+proficiency+asleep+loc_eva"] * 5,
        }
    )
    curves = []
    for i in range(n):
        c = _curve(1.0 + i)
        # the reference ignores the actor context: three cells share each curve
        ref = c["policy"] == REF
        c.loc[ref, "cum_regret_mean"] = (1.0 + i // 3) * np.sqrt(c.loc[ref, "event"])
        curves.append((f"cell {i}", c))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sweep.overlaid_regret(curves, tmp_path, [POL, REF], cells=cells)
    fig = kept["sweep_regret_curves"]
    notes = {ax.get_title(): [t.get_text() for t in ax.texts] for ax in fig.axes}
    assert notes[POL] == []
    assert notes[REF] == ["10 of 15 cells repeat another cell's curve\n(drawn on top of it)"]
    assert fig.axes[0].get_yscale() == "symlog"


@pytest.mark.slow
def test_a_swept_seed_gets_integer_ticks_and_no_line_between_seeds(tmp_path, kept):
    cells = pd.DataFrame(
        {
            "cell": ["s1", "s2", "s3"],
            "rewards.population_seed": [1, 2, 3],
            "crossover": [735.0, np.nan, 192.0],
            "ratio": [0.67, 0.35, 0.44],
            "ratio_lo": [0.55, 0.27, 0.36],
            "ratio_hi": [0.80, 0.43, 0.53],
        }
    )
    sweep.swept_quantity(cells, tmp_path, POL, REF)
    fig = kept["sweep_quantity"]
    top, bottom = fig.axes[0], fig.axes[1]
    fig.canvas.draw()
    assert {line.get_linestyle() for line in top.get_lines() if len(line.get_xdata()) == 3} == {
        "None"
    }
    ticks = [t for t in bottom.get_xticks() if 1 <= t <= 3]
    assert ticks == [1, 2, 3]
    # the ratio axis of 0.27 to 1 labels more than 0.5 and 1
    labels = [t.get_text() for t in top.get_yticklabels() if t.get_text()]
    assert {"0.3", "0.5", "1"} <= set(labels) and len(labels) >= 4


def test_a_sampled_sweep_of_four_fields_draws_points_without_a_legend_per_cell(tmp_path, kept):
    """regimes.yaml's design: every cell its own combination of the other fields. One
    point a cell, no legend (64 legend entries a panel covered the data), laid out
    without matplotlib's tight-layout warning."""
    rng = np.random.default_rng(3)
    n = 40
    cells = pd.DataFrame(
        {
            "cell": [f"sample-{i:02d}" for i in range(n)],
            "humans.proficiency_step": rng.uniform(0, 0.1, n).round(4),
            "humans.proficiency_cap": rng.uniform(1.2, 200, n).round(3),
            "actors.crew": rng.integers(1, 5, n),
            "drift.sd_per_sol": rng.uniform(0, 0.1, n).round(4),
            "ratio": rng.uniform(0.3, 10, n),
        }
    )
    cells["ratio_lo"], cells["ratio_hi"] = cells["ratio"] * 0.8, cells["ratio"] * 1.2
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sweep.swept_quantity(cells, tmp_path, POL, REF)
    fig = kept["sweep_quantity"]
    assert len(fig.axes) == 4
    assert all(ax.get_legend() is None for ax in fig.axes)
    # one series of n points a panel, in one colour
    for ax in fig.axes:
        (points,) = [
            line
            for line in ax.get_lines()
            if len(line.get_xdata()) == n and line.get_marker() == "o"
        ]
        assert points.get_linestyle() == "None"
