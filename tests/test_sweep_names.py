"""Folder names of sweep cells (mission.config.grid.value_slug and expand_sweep).

Names must be informative for list and mapping values, safe on every file
system, short, and distinct across cells.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from conftest import small_scenario

from mission.config import expand_sweep, load_scenario
from mission.config.grid import grid_slugs, value_slug

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
SAFE = re.compile(r"^[A-Za-z0-9._+=-]+$")


def _names(grid: dict) -> list[str]:
    return [c.name for c in expand_sweep(small_scenario(sweep={"grid": grid}))]


def test_empty_mapping_is_default_and_mappings_are_key_value():
    assert value_slug({}) == "default"
    assert value_slug({"proficiency_cap": 2.0}) == "proficiency_cap-2"
    assert value_slug({"crew": 2, "ground": 2}) == "crew-2+ground-2"
    assert value_slug({"proficiency_step": 0.01}) == "proficiency_step-0.01"


def test_lists_are_joined_by_plus():
    assert value_slug(["time_awake", "stress"]) == "time_awake+stress"
    assert value_slug([]) == "empty"


def test_scalars_keep_their_old_names():
    # Existing sweep folders of scalar values must still be found by --resume.
    assert [value_slug(v) for v in (1, 2.5, "abc", None, True)] == [
        "1",
        "2.5",
        "abc",
        "null",
        "true",
    ]


def test_sweep_over_humans_mappings():
    names = _names({"humans": [{}, {"proficiency_cap": 2.0}, {"proficiency_step": 0.0}]})
    assert names == [
        "humans=default",
        "humans=proficiency_cap-2",
        "humans=proficiency_step-0",
    ]


def test_long_values_fall_back_to_grid_index():
    long = ["time_awake", "time_in_location", "time_since_food", "stress"]
    names = _names({"context.actor": [long, [*long, "proficiency"], ["stress"]]})
    assert names == ["actor=v0", "actor=v1", "actor=stress"]


def test_colliding_slugs_get_their_index():
    # "a b" and "a_b" both sanitise to a_b; each gets its position in the grid.
    assert grid_slugs(["a b", "a_b", "c"]) == ["a_b-0", "a_b-1", "c"]
    # A suffixed slug that equals another value's own slug is disambiguated again.
    slugs = grid_slugs(["a b", "a_b", "a_b-1"])
    assert len(set(slugs)) == 3
    # The same mapping written twice (2 and 2.0) names two folders, not one.
    assert grid_slugs([{"cap": 2}, {"cap": 2.0}]) == ["cap-2-0", "cap-2-1"]


def test_same_value_twice_in_grid_gives_distinct_cells():
    names = _names({"humans": [{}, {}]})
    assert names == ["humans=default-0", "humans=default-1"]


@pytest.mark.parametrize(
    "name", ["sensitivity.yaml", "robustness.yaml", "scaling.yaml", "beat_static.yaml"]
)
def test_repository_sweeps_have_short_safe_unique_names(name: str):
    cells = expand_sweep(load_scenario(SCENARIOS / name))
    names = [c.name for c in cells]
    assert len(set(names)) == len(names)
    for cell in cells:
        assert SAFE.match(cell.name), cell.name
        assert "=x" not in cell.name
        for part in cell.name.split("__"):
            field, value = part.split("=", 1)
            assert len(value) <= 42, part
            assert value not in ("", "_")


def test_sensitivity_names_are_informative():
    names = {c.name for c in expand_sweep(load_scenario(SCENARIOS / "sensitivity.yaml"))}
    assert "humans=default__actor=v0" in names
    assert "humans=proficiency_cap-2__actor=v1" in names
    scaling = {c.name for c in expand_sweep(load_scenario(SCENARIOS / "scaling.yaml"))}
    assert "actors=crew-10+ground-10__subtasks=9" in scaling
