"""Figures drawn in worker processes (analysis.figure_files.Drawer): the same files, the
same bytes and the same list as drawn one after the other, errors raised in the caller,
and a planning process that never imports matplotlib."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from analysis import write_figures
from analysis.figure_files import Drawer
from analysis.figures.trace import trace_figure
from analysis.paired import write_paired_figure
from ledger.read import _in_appearance_order, _used_in_appearance_order

try:
    from analysis_fixtures import make_ledger, make_trace, write_study, write_sweep
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, make_trace, write_study, write_sweep


def _files(paths):
    return [(p.name, p.read_bytes()) for p in paths]


@pytest.mark.slow
def test_workers_write_the_bytes_and_the_list_drawn_here(tmp_path):
    study = write_study(tmp_path / "study", make_ledger(runs=4, events=60), make_trace())
    here = write_figures(study, tmp_path / "here")
    with Drawer(2) as drawer:
        there = write_figures(study, tmp_path / "there", drawer=drawer)
        assert len(here) == 16  # 8 figures, each a PNG and an SVG
        assert _files(there) == _files(here)
        # a drawer is reused: a sweep's cells and its own figures, in order
        sweep, _ = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), events=80)
        cells = write_figures(sweep, drawer=drawer)
    assert _files(cells) == _files(write_figures(sweep))
    cell_names = {d.name for d in sweep.iterdir() if (d / "ledger.csv").is_file()}
    assert len(cell_names) == 2
    assert {p.parent.parent.name for p in cells} == {"sweep", *cell_names}


@pytest.mark.slow
def test_a_figure_that_fails_in_a_worker_raises_its_error_here(tmp_path):
    with Drawer(2) as drawer:
        drawer.draw(write_paired_figure, folder=tmp_path, runs=pd.DataFrame(), name="x")
        with pytest.raises(KeyError):
            drawer.paths()
        # the pool still draws after one figure failed
        drawer.draw(
            trace_figure,
            folder=write_study(tmp_path / "s", make_ledger(), make_trace()),
            out_dir=tmp_path / "f",
        )
        assert [p.suffix for p in drawer.paths()] == [".png", ".svg"]


@pytest.mark.slow
def test_a_drawer_without_workers_draws_at_once(tmp_path):
    study = write_study(tmp_path / "study", make_ledger(runs=2, events=30), make_trace())
    drawer = Drawer()
    drawer.draw(trace_figure, folder=study, out_dir=tmp_path / "f")
    # written before paths() is asked for: nothing is left waiting
    assert sorted(p.name for p in (tmp_path / "f").iterdir()) == [
        "actor_trace.png",
        "actor_trace.svg",
    ]
    assert [p.name for p in drawer.paths()] == ["actor_trace.png", "actor_trace.svg"]
    assert drawer.paths() == []


@pytest.mark.slow
def test_a_figure_server_that_cannot_start_leaves_the_figures_drawn_here(tmp_path, monkeypatch):
    import errno

    import analysis.figure_files as figure_files

    def refused() -> None:
        raise BlockingIOError(errno.EAGAIN, "Resource temporarily unavailable")

    monkeypatch.setattr(figure_files, "_start_forkserver", refused)
    monkeypatch.setattr(figure_files, "_worker_count", lambda: 2)
    figure_files.start_server()  # the CLI's early start: quietly nothing
    study = write_study(tmp_path / "study", make_ledger(runs=2, events=30), make_trace())
    with Drawer(2) as drawer:
        drawer.draw(trace_figure, folder=study, out_dir=tmp_path / "f")
        assert drawer._pool is None  # drawn at once, in this process
        assert [p.name for p in drawer.paths()] == ["actor_trace.png", "actor_trace.svg"]


@pytest.mark.slow
def test_planning_and_reporting_import_no_matplotlib():
    # the process handing its figures to workers: statistics, figure plans, report.html
    code = (
        "import sys\n"
        "import analysis.digest, analysis.tables, analysis.html_report\n"
        "import analysis.figures, analysis.figure_files\n"
        "from analysis.figures import draw_study_figures, Styles, change_rates\n"
        "import mission.cli.analyze, mission.cli.run\n"
        "assert not [m for m in sys.modules if m.startswith('matplotlib')], 'matplotlib'\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


@pytest.mark.slow
def test_the_figure_workers_import_no_solver_and_no_scipy_stats():
    # what the figure server preloads (its imports compete with a study's workers for
    # the cores): none of it solves for a Tukey quantile or runs a scipy.stats test
    code = (
        "import importlib, sys\n"
        "from analysis.figure_files import _PRELOAD\n"
        "for module in _PRELOAD[1:]:\n"
        "    importlib.import_module(module)\n"
        "heavy = [m for m in ('scipy.optimize', 'scipy.stats') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def _series(codes, categories):
    return pd.Series(pd.Categorical.from_codes(np.asarray(codes), categories=categories))


@pytest.mark.parametrize(
    "series",
    [
        _series([2, 2, 0, 1, 0], ["a", "b", "c"]),  # used, appearing out of order
        _series([3, 3, 1, 3], ["b", "NA", "a", "zz", "c"]),  # unused categories
        _series([0, 1, 2], ["x", "y", "z"]),  # already tidy: the same series
        _series(np.arange(100) % 70, [f"c{i}" for i in range(80)]),  # many: the sort
        pd.Series(pd.Categorical([], categories=["a"])),
    ],
)
def test_used_categories_in_appearance_order_as_before(series):
    expected = _in_appearance_order(series.cat.remove_unused_categories())
    got = _used_in_appearance_order(series)
    pd.testing.assert_series_equal(got, expected)
    assert got.cat.codes.dtype == expected.cat.codes.dtype


def test_a_missing_category_is_refused_as_before():
    series = pd.Series(pd.Categorical(["p", None, "q"]))
    with pytest.raises(ValueError):
        _in_appearance_order(series.cat.remove_unused_categories())
    with pytest.raises(ValueError):
        _used_in_appearance_order(series)
