"""write_figures on synthetic result folders: every expected file exists and is not empty."""

from __future__ import annotations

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
    stems = ["cumulative_regret", "regret_per_event", "single_run"]
    if with_trace:
        stems.append("actor_trace")
    assert _names(paths) == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    assert all(p.parent == folder / "figures" for p in paths)
    _check(paths)


def test_sweep_figures(tmp_path):
    folder, _ = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3, 5), events=200)
    out = tmp_path / "out"
    paths = write_figures(folder, out)
    stems = ["crossover_scaling", "relative_regret"]
    assert _names(paths) == {f"{s}.{ext}" for s in stems for ext in ("png", "svg")}
    assert all(p.parent == out for p in paths)
    _check(paths)


def test_policy_colours_are_stable_and_distinct():
    assert policy_colour("linucb_hybrid") != policy_colour("informed_static")
    assert policy_colour("my_new_policy") == policy_colour("my_new_policy")


def test_value_sweep_has_no_scaling_figure(tmp_path):
    folder, _ = write_value_sweep(tmp_path / "sweep", runs=2, events=120)
    paths = write_figures(folder, tmp_path / "out")
    assert _names(paths) == {"relative_regret.png", "relative_regret.svg"}
    _check(paths)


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


def test_relative_regret_ticks_are_short_and_never_overlap(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from analysis import figures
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

    monkeypatch.setattr(figures, "_save", keep)
    figures.relative_regret(cells, tmp_path)
    fig = seen["fig"]
    ax = fig.axes[0]
    texts = _tick_texts(ax)
    assert len(texts) == len(cells) and len(set(texts)) == len(texts)
    assert all(len(line) <= 60 for t in texts for line in t.splitlines())
    assert not any("[" in t or "{" in t for t in texts), texts
    assert "default | base" in texts and "proficiency_cap=2 | +proficiency" in texts
    angle = ax.get_xticklabels()[0].get_rotation()
    assert angle > 0, "twelve long labels need rotating"
    assert not figures.tick_labels_overlap(fig, ax, angle)
    plt.close(fig)


def test_fit_tick_labels_keeps_short_labels_horizontal():
    import matplotlib.pyplot as plt

    from analysis.figures import fit_tick_labels, tick_labels_overlap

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
    from analysis.load import FIGURE_COLUMNS, load

    study = write_study(tmp_path / "study", make_ledger(runs=4, events=30))
    alone = {p.name: p.read_bytes() for p in write_figures(study, tmp_path / "alone")}
    ledger = load(study, columns=FIGURE_COLUMNS)
    shared = write_figures(
        study, tmp_path / "shared", ledger=ledger, report=analyze(study, ledger=ledger)
    )
    assert {p.name: p.read_bytes() for p in shared} == alone
    # a report made for another crossover pair is not reused for this one
    other = analyze(study, ledger=ledger, policy="random", reference="informed_static", z=2.0)
    again = write_figures(study, tmp_path / "again", ledger=ledger, report=other)
    assert {p.name: p.read_bytes() for p in again} == alone
