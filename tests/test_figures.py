"""write_figures on synthetic result folders: every expected file exists and is not empty."""

from __future__ import annotations

import pytest

from analysis import write_figures
from analysis.figures import policy_colour

try:
    from analysis_fixtures import make_ledger, make_trace, write_study, write_sweep
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, make_trace, write_study, write_sweep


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
