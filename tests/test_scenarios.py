"""Every scenario in scenarios/ validates, and each sweep expands to the grid it declares.

Fast: nothing is run, only validated and expanded.
"""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import pytest

import policies.exploit  # noqa: F401  registers proficiency_ucb (used by beat_static.yaml)
from mission.config import expand_sweep, load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
FILES = sorted(SCENARIOS.glob("*.yaml"))


def _get(resolved: dict, dotted: str):
    node = resolved
    for part in dotted.split("."):
        node = node[part]
    return node


def _kinds(scenario) -> tuple[int, int]:
    kinds = [a.kind for a in scenario.actors]
    return kinds.count("crew"), kinds.count("ground")


def _check_applied(cell, dotted: str, value) -> None:
    """The cell's validated scenario really carries the swept value."""
    s = cell.scenario
    if dotted == "subtasks":
        expected = value if isinstance(value, int) else len(value)
        assert len(s.subtasks) == expected
    elif dotted == "actors":
        assert _kinds(s) == (value.get("crew", 0), value.get("ground", 0))
    elif dotted in ("actors.crew", "actors.ground"):
        index = 0 if dotted.endswith("crew") else 1
        assert _kinds(s)[index] == value
    else:
        got = _get(s.resolved(), dotted)
        if isinstance(value, dict):
            for key, v in value.items():
                assert got[key] == v, (dotted, key)
        else:
            assert got == value, dotted


def test_there_are_scenarios():
    names = {f.name for f in FILES}
    expected = {
        "mars_sol.yaml",
        "mars_sol_10x10.yaml",
        "scaling.yaml",
        "robustness.yaml",
        "sensitivity.yaml",
    }
    assert expected <= names


@pytest.mark.parametrize("path", FILES, ids=[f.name for f in FILES])
def test_validates_and_expands(path: Path):
    scenario = load_scenario(path)
    cells = expand_sweep(scenario)
    if scenario.sweep is None:
        assert len(cells) == 1 and cells[0].name == ""
        return
    if scenario.sweep.design != "grid":
        # sampled or listed cells (tests/test_sweep_designs.py): each value is applied
        assert len({c.name for c in cells}) == len(cells), "two cells share a folder name"
        per_grid_cell = math.prod(len(v) for v in (scenario.sweep.grid or {}).values())
        expected = (scenario.sweep.samples or 0) * per_grid_cell or len(scenario.sweep.cells or [])
        assert len(cells) == expected
        for cell in cells:
            for dotted, value in cell.values.items():
                _check_applied(cell, dotted, value)
        return
    grid = scenario.sweep.grid
    keys = list(grid)
    combos = list(itertools.product(*(grid[k] for k in keys)))
    assert len(cells) == math.prod(len(v) for v in grid.values()) == len(combos)
    assert len({c.name for c in cells}) == len(cells), "two cells share a folder name"
    for cell, combo in zip(cells, combos, strict=True):
        assert cell.values == dict(zip(keys, combo, strict=True))
        for dotted, value in cell.values.items():
            _check_applied(cell, dotted, value)
        # a cell keeps everything that is not swept
        assert cell.scenario.runs == scenario.runs
        assert [p.display for p in cell.scenario.policies] == list(scenario.policy_labels)


def test_baseline_10x10():
    s = load_scenario(SCENARIOS / "mars_sol_10x10.yaml")
    base = load_scenario(SCENARIOS / "mars_sol.yaml")
    assert _kinds(s) == (10, 10)
    assert s.subtask_names == base.subtask_names
    assert s.clock == base.clock and s.humans == base.humans and s.failures == base.failures
    assert s.policy_labels == base.policy_labels


@pytest.mark.parametrize("name", ["scaling.yaml", "scaling_no_learning.yaml"])
def test_scaling_grid(name: str):
    s = load_scenario(SCENARIOS / name)
    cells = expand_sweep(s)
    counts = sorted({_kinds(c.scenario) for c in cells})
    assert all(crew == ground for crew, ground in counts), "crew/controllers split evenly"
    totals = sorted({crew + ground for crew, ground in counts})
    assert totals[0] <= 4 and totals[-1] >= 20
    types = sorted({len(c.scenario.subtasks) for c in cells})
    assert types[0] <= 1 and types[-1] >= 9
    assert len(cells) == len(totals) * len(types)
    assert {"linucb_hybrid", "informed_static"} <= set(s.policy_labels)


def test_scaling_literal_and_variant():
    literal = load_scenario(SCENARIOS / "scaling.yaml")
    variant = load_scenario(SCENARIOS / "scaling_no_learning.yaml")
    assert literal.humans.proficiency_step == 0.1 and literal.humans.proficiency_cap is None
    assert variant.humans.proficiency_step == 0.0
    assert variant.sweep.grid == literal.sweep.grid and variant.clock == literal.clock


def test_robustness():
    s = load_scenario(SCENARIOS / "robustness.yaml")
    assert s.runs == 100
    cells = expand_sweep(s)
    priors = [c.scenario.crew.transition_prior for c in cells]
    assert any(p is None for p in priors), "an unperturbed cell to compare with"
    concentrations = {p.concentration for p in priors if p is not None}
    assert len(concentrations) >= 1
    literal = [
        c for c in cells if c.scenario.humans == load_scenario(SCENARIOS / "mars_sol.yaml").humans
    ]
    assert literal, "the literal human model is one of the cells"


def test_sensitivity_varies_learning_and_context():
    s = load_scenario(SCENARIOS / "sensitivity.yaml")
    cells = expand_sweep(s)
    humans = {
        (c.scenario.humans.proficiency_step, c.scenario.humans.proficiency_cap) for c in cells
    }
    assert (0.1, None) in humans, "the literal model is a cell"
    assert any(cap is not None for _, cap in humans)
    assert any(step < 0.1 for step, _ in humans)
    contexts = {tuple(c.scenario.context.actor) for c in cells}
    assert ("time_awake", "time_in_location", "time_since_food", "stress") in contexts
    assert any("proficiency" in ctx for ctx in contexts)
    assert any("asleep" in ctx or "loc_eva" in ctx for ctx in contexts)
