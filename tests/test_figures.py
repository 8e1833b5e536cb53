"""write_figures on synthetic result folders: every expected file exists and is not empty."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import write_figures
from analysis.figures import policy_colour

try:
    from analysis_fixtures import (
        make_ledger,
        make_trace,
        write_study,
        write_sweep,
        write_value_sweep,
    )
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import (
        make_ledger,
        make_trace,
        write_study,
        write_sweep,
        write_value_sweep,
    )


def _names(paths):
    return {p.name for p in paths}


def _check(paths):
    for path in paths:
        assert path.is_file() and path.stat().st_size > 1000, path
        head = path.read_bytes()[:8]
        if path.suffix == ".png":
            assert head.startswith(b"\x89PNG")
        else:
            assert b"<svg" in path.read_bytes()[:2000]


@pytest.mark.slow
@pytest.mark.parametrize("with_trace", [True, False])
def test_study_figures(tmp_path, with_trace):
    ledger = make_ledger(runs=4, events=150)
    folder = write_study(tmp_path / "study", ledger, make_trace() if with_trace else None)
    paths = write_figures(folder)
    stems = ["cumulative_regret", "crossover", "regret_per_event", "single_run"]
    stems += ["outcomes_over_time", "actor_share", "paired"]
    if with_trace:
        stems.append("actor_trace")
    assert _names(paths) == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    assert all(p.parent == folder / "figures" for p in paths)
    _check(paths)


@pytest.mark.slow
def test_sweep_figures(tmp_path):
    folder, _ = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3, 5), events=200)
    out = tmp_path / "out"
    paths = write_figures(folder, out)
    stems = ["crossover_scaling", "relative_regret", "sweep_regret_curves", "sweep_quantity"]
    stems.append("regimes")  # actors.crew varies: the regime map against it
    assert _names(paths) == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    assert all(p.parent == out for p in paths)
    _check(paths)


def test_policy_colours_are_stable_and_distinct():
    assert policy_colour("linucb_hybrid") != policy_colour("informed_static")
    assert policy_colour("my_new_policy") == policy_colour("my_new_policy")


def test_every_label_gets_its_own_colour_and_style_whatever_the_labels():
    from analysis.labels import PALETTE, label_styles

    # the case: a discounted LinUCB beside the hybrid one, and user labels
    labels = ["linucb_hybrid", "linucb_discounted", "mine_a", "mine_b", "random"]
    styles = label_styles(labels)
    assert len({c for c, _ in styles.values()}) == len(labels)
    assert all(c in PALETTE for c, _ in styles.values())
    # more labels than colours: (colour, line style) pairs stay distinct
    many = [f"policy_{i}" for i in range(20)]
    pairs = label_styles(many)
    assert len(set(pairs.values())) == 20
    assert {s for _, s in pairs.values()} >= {"-", "--", ":"}
    # the known policies keep their colour in any scenario that has them
    assert label_styles(["x", "linucb_hybrid"])["linucb_hybrid"] == styles["linucb_hybrid"]


def test_drift_changes_and_earth_actors_from_the_resolved_scenario():
    from analysis.figures import drift_changes, earth_actors

    scenario = {
        "clock": {"hours_per_day": 24.0},
        "actors": {"crew": ["Hab-1"], "ground": ["Earth-1", "Earth-2"]},
        "drift": {
            "steps": [
                {"sol": 4.5, "actor": "B", "change": "redraw"},
                {"sol": 2.5, "actor": "A", "change": "scale"},
            ]
        },
    }
    changes = drift_changes(scenario)
    assert [c.hours for c in changes] == [60.0, 108.0]
    assert changes[0].text.startswith("A injured") and "replaced" in changes[1].text
    assert earth_actors(scenario) == ["Earth-1", "Earth-2"]
    assert drift_changes({}) == [] and earth_actors(None) == []


def test_regret_rate_before_and_after_a_change_is_the_known_rate():
    from analysis.figures import Change, change_rates

    # two runs, bins of 1 h, regret 1 per request before hour 10 and 3 after
    rows = []
    for run in (0, 1):
        for b in range(20):
            rows.append(
                {"policy": "p", "run": run, "bin": b, "n": 4, "regret": 4.0 * (1 if b < 10 else 3)}
            )
    bins = pd.DataFrame(rows)
    rates = change_rates(bins, 1.0, [Change(10.0, "x")], window=5.0)
    assert rates["before"].iloc[0] == pytest.approx(1.0)
    assert rates["after"].iloc[0] == pytest.approx(3.0)


def test_paired_ratio_interval_shrinks_with_correlated_runs():
    from analysis.figures import ratio_interval

    rng = np.random.default_rng(1)
    world = rng.normal(100, 20, 50)  # the same worlds for both policies
    runs = pd.DataFrame(
        {
            "policy": ["a"] * 50 + ["b"] * 50,
            "run": list(range(50)) * 2,
            "final_cum_regret": np.r_[0.5 * world + rng.normal(0, 1, 50), world],
        }
    )
    ratio, lo, hi = ratio_interval(runs, "a", "b")
    assert ratio == pytest.approx(0.5, abs=0.01)
    # paired: the common world cancels, so the interval is far narrower than 0.1
    assert lo < ratio < hi and hi - lo < 0.02


@pytest.mark.slow
def test_value_sweep_has_no_scaling_figure(tmp_path):
    folder, _ = write_value_sweep(tmp_path / "sweep", runs=2, events=120)
    paths = write_figures(folder, tmp_path / "out")
    names = _names(paths)
    assert {"relative_regret.png", "relative_regret.svg"} <= names
    assert not any(n.startswith("crossover_scaling") for n in names)
    _check(paths)


@pytest.mark.slow
def test_scaling_figure_of_actors_only(tmp_path):
    folder, _ = write_value_sweep(
        tmp_path / "sweep",
        humans=({}, {"proficiency_cap": 2.0}),
        contexts=(["time_awake", "stress"],),
        n_actors=(4, 8),
        runs=2,
        events=150,
    )
    paths = write_figures(folder, tmp_path / "out")
    assert "crossover_scaling.png" in _names(paths)
    _check(paths)


def _tick_texts(ax):
    return [t.get_text() for t in ax.get_xticklabels()]


@pytest.mark.slow
def test_relative_regret_ticks_are_short_and_never_overlap(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from analysis.stats import cell_crossover_row, relative_row, summary_table

    folder, index = write_value_sweep(tmp_path / "sweep", runs=2, events=120)
    rows = []
    for cell in index.to_dict("records"):
        ledger = make_ledger(runs=2, events=60, seed=len(rows))
        row = cell_crossover_row(ledger, cell, "linucb_hybrid", "informed_static", 5.0)
        row.update(relative_row(summary_table(ledger), "linucb_hybrid", "informed_static"))
        rows.append(row)
    cells = pd.DataFrame(rows)
    seen = {}

    def keep(fig, out_dir, name):  # inspect the figure instead of closing it
        seen["fig"] = fig
        return []

    from analysis.figures import sweep

    monkeypatch.setattr(sweep, "save", keep)
    sweep.relative_regret(cells, tmp_path)
    fig = seen["fig"]
    ax = fig.axes[0]
    texts = _tick_texts(ax)
    assert len(texts) == len(cells) and len(set(texts)) == len(texts)
    assert all(len(line) <= 60 for t in texts for line in t.splitlines())
    assert not any("[" in t or "{" in t for t in texts), texts
    assert "default | base" in texts and "proficiency_cap=2 | +proficiency" in texts
    angle = ax.get_xticklabels()[0].get_rotation()
    assert angle > 0, "twelve long labels need rotating"
    assert not sweep.tick_labels_overlap(fig, ax, angle)
    plt.close(fig)


@pytest.mark.slow
def test_fit_tick_labels_keeps_short_labels_horizontal():
    import matplotlib.pyplot as plt

    from analysis.figures.sweep import fit_tick_labels, tick_labels_overlap

    fig, ax = plt.subplots(figsize=(6, 3))
    ax.bar(range(3), [1, 2, 3])
    ax.set_xticks(range(3), ["a", "b", "c"])
    assert fit_tick_labels(fig, ax) == 0.0
    ax.set_xticks(range(3), ["a very long label " * 3] * 3)
    angle = fit_tick_labels(fig, ax)
    assert angle > 0 and not tick_labels_overlap(fig, ax, angle)
    plt.close(fig)


@pytest.mark.slow
def test_figures_from_a_report_equal_figures_computed_afresh(tmp_path):
    # the CLI hands write_figures the ledger and analyze()'s report; the files must
    # be the bytes write_figures makes on its own from the folder
    from analysis import analyze
    from ledger.read import DIGEST_COLUMNS, load

    study = write_study(tmp_path / "study", make_ledger(runs=4, events=30))
    alone = {p.name: p.read_bytes() for p in write_figures(study, tmp_path / "alone")}
    ledger = load(study, columns=DIGEST_COLUMNS)
    shared = write_figures(
        study, tmp_path / "shared", ledger=ledger, report=analyze(study, ledger=ledger)
    )
    assert {p.name: p.read_bytes() for p in shared} == alone
    # a report made for another crossover pair is not reused for this one
    other = analyze(study, ledger=ledger, policy="random", reference="informed_static", z=2.0)
    again = write_figures(study, tmp_path / "again", ledger=ledger, report=other)
    assert {p.name: p.read_bytes() for p in again} == alone


def test_the_trace_shades_each_location_span_in_its_colour_on_every_panel(monkeypatch):
    import matplotlib.pyplot as plt
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import to_rgba

    from analysis.figures import trace
    from analysis.figures.style import LOCATION_COLOURS

    kept = {}
    monkeypatch.setattr(trace, "save", lambda fig, out_dir, name: kept.setdefault(name, fig))
    # Hab-1 sleeps while (hours % 24.66) < 8, sampled every half hour
    trace.actor_trace(make_trace(hours=60.0), "unused", actor="Hab-1")
    fig = kept["actor_trace"]
    spans = [(0.0, 8.0), (8.0, 25.0), (25.0, 33.0), (33.0, 49.5), (49.5, 57.5), (57.5, 59.5)]
    where = ["sleeping", "habitat"] * 3
    assert len(fig.axes) == 4
    for ax in fig.axes:
        shades = [c for c in ax.collections if isinstance(c, PolyCollection)]
        assert len(shades) == 1 and not ax.patches  # one artist, not a patch a span
        paths = shades[0].get_paths()
        assert [(p.vertices[:, 0].min(), p.vertices[:, 0].max()) for p in paths] == spans
        # as tall as the axes, whatever the data's range
        assert all((p.vertices[:, 1].min(), p.vertices[:, 1].max()) == (0, 1) for p in paths)
        assert shades[0].get_transform() == ax.get_xaxis_transform()
        expected = [to_rgba(LOCATION_COLOURS[w], 0.25) for w in where]
        assert np.allclose(shades[0].get_facecolor(), expected)
    plt.close(fig)


def test_a_tables_policies_are_its_used_categories_in_their_order():
    from analysis.figures.inputs import _policies

    policy = pd.Categorical(["b", "a", None, "b"], categories=["c", "b", "a"])
    assert _policies(pd.DataFrame({"policy": policy})) == ["b", "a"]
    assert _policies(pd.DataFrame({"policy": ["y", "x", "y"]})) == ["y", "x"]
