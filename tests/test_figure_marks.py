"""What the study's figures draw (issue 32 item 1), read from the matplotlib figure
itself before it is saved: positions, scales, panels and legends, not pixels."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis.digest import read_digest
from analysis.runs import run_mean_ci

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study


@pytest.fixture(scope="module")
def digest(tmp_path_factory):
    folder = write_study(tmp_path_factory.mktemp("study"), make_ledger(runs=4, events=150))
    return read_digest(folder)


@pytest.fixture
def drawn(monkeypatch):
    """The figures a drawing function makes, kept open instead of saved."""
    import analysis.figures.outcomes as outcomes
    import analysis.figures.regret as regret
    import analysis.paired as paired

    figures = []

    def keep(fig, out_dir, name):
        figures.append(fig)
        return []

    for module in (regret, outcomes):
        monkeypatch.setattr(module, "save", keep)
    monkeypatch.setattr(paired, "save", keep)
    yield figures
    import matplotlib.pyplot as plt

    for fig in figures:
        plt.close(fig)


def test_regret_per_event_puts_each_policys_mean_at_its_value(digest, drawn, tmp_path):
    from analysis.figures.regret import regret_per_event

    regret_per_event(None, tmp_path, runs=digest.runs)
    (fig,) = drawn
    ax = fig.axes[0]
    # a linear axis from at most 0: a dot's position is its value (no symlog bar)
    assert ax.get_xscale() == "linear" and ax.get_xlim()[0] <= 0
    assert not ax.patches  # no bars
    table = run_mean_ci(None, runs=digest.runs).sort_values("mean")
    dots = [line for line in ax.lines if line.get_marker() == "o"]
    assert [float(d.get_xdata()[0]) for d in dots] == pytest.approx(list(table["mean"]))
    # ranked: the lowest regret on the top row (y axis inverted)
    assert [t.get_text() for t in ax.get_yticklabels()] == list(table["policy"])
    assert ax.get_ylim()[0] > ax.get_ylim()[1]
    # each row prints its mean and interval, the same digits as the tables
    texts = " ".join(t.get_text() for t in ax.texts)
    from analysis.numbers import fmt

    for row in table.itertuples():
        assert f"{fmt(row.mean)} [{fmt(row.ci_low)}, {fmt(row.ci_high)}]" in texts


def test_regret_per_event_shows_an_interval_below_zero(drawn, tmp_path):
    from analysis.figures.regret import regret_per_event

    # two runs far apart: the t interval of the mean reaches below zero
    runs = pd.DataFrame(
        {
            "policy": pd.Categorical(["a", "a", "b", "b"]),
            "run": [0, 1, 0, 1],
            "mean_regret": [0.1, 3.0, 1.0, 1.1],
            "final_regret": [1.0, 30.0, 10.0, 11.0],
            "reward_sum": [1.0, 1.0, 1.0, 1.0],
            "events": [10, 10, 10, 10],
        }
    )
    regret_per_event(None, tmp_path, runs=runs)
    ax = drawn[0].axes[0]
    low = run_mean_ci(None, runs=runs)["ci_low"].min()
    assert low < 0 and ax.get_xlim()[0] < low


def test_actor_share_fills_every_bin_and_gives_the_spare_panel_to_the_legend(
    digest, drawn, tmp_path
):
    from analysis.figures.outcomes import actor_share

    actors = digest.actors
    policies = list(actors["policy"].cat.categories)
    assert len(policies) % 2 == 1  # an odd count leaves a slot in two columns
    width = digest.bin_hours
    actor_share(actors, width, tmp_path)
    (fig,) = drawn
    panels = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in panels] == policies
    end = (actors["bin"].max() + 1) * width
    for ax in panels:
        # the stacks start at the mission's start and end at the last bin's end:
        # no blank strip at either side
        assert ax.get_xlim() == pytest.approx((0, end))
        xs = np.concatenate([c.get_paths()[0].vertices[:, 0] for c in ax.collections])
        assert xs.min() == pytest.approx(0) and xs.max() == pytest.approx(end)
        assert ax.title.get_fontsize() >= 12
    spare = [ax for ax in fig.axes if not ax.get_title()]
    assert len(spare) == 1 and spare[0].get_legend() is not None
    assert not spare[0].axison  # no empty frame


def test_task_outcomes_draws_goals_only_when_they_differ_from_tasks(drawn, tmp_path):
    from analysis.figures.outcomes import task_outcomes

    table = pd.DataFrame(
        {
            "policy": pd.Categorical(["a", "a", "b", "b"]),
            "run": [0, 1, 0, 1],
            "events": [10, 12, 11, 9],
            "tasks_done": [5.0, 6.0, 4.0, 5.0],
        }
    )
    task_outcomes(table.assign(goals_done=table["tasks_done"]), tmp_path)
    titles = [ax.get_title() for ax in drawn[-1].axes if ax.get_visible()]
    assert not any(t.startswith("goals") for t in titles)
    assert any("tasks = goals" in t for t in titles)
    task_outcomes(table.assign(goals_done=[2.0, 3.0, 2.0, 2.0]), tmp_path)
    titles = [ax.get_title() for ax in drawn[-1].axes if ax.get_visible()]
    assert any(t.startswith("goals") for t in titles)
    assert not any("tasks = goals" in t for t in titles)


def test_single_run_legend_counts_each_policys_asleep_choices(digest, drawn, tmp_path):
    from analysis.figures.regret import single_run

    first = digest.first_run
    single_run(first, tmp_path)
    labels = drawn[0].axes[0].get_legend_handles_labels()[1]
    for policy, group in first.groupby("policy", observed=True):
        n = int(group["asleep"].astype(bool).sum())
        assert f"{policy}: {n:,} asleep choices" in labels
    assert any("asleep" in label and "off-duty" in label for label in labels)


def test_paired_figure_says_what_the_black_mark_is(digest, drawn, tmp_path):
    from analysis.paired import write_paired_figure

    write_paired_figure(tmp_path, digest.runs, reference="random", figures_dir=tmp_path)
    (fig,) = drawn
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert "one run" in texts and any(t.startswith("mean of the runs") for t in texts)
    assert "no run" in legend.get_title().get_text()


@pytest.mark.slow  # draws every figure of a study (about 3 s)
def test_no_crossover_figure_when_its_pair_is_absent_from_the_study(tmp_path):
    from analysis import write_figures

    # mars_sol_ope's policies: neither linucb_hybrid nor informed_static
    ledger = make_ledger(runs=3, events=60, policies=("random", "eg01"))
    folder = write_study(tmp_path / "study", ledger)
    names = {p.stem for p in write_figures(folder)}
    assert "crossover" not in names and "cumulative_regret" in names
