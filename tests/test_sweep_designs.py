"""Sweep designs (mission.config.grid.expand_sweep): a list of cells, Latin hypercube
and Sobol samples of ranges (seeded from the study's seed), a grid crossed with them;
whole-number fields rounded, logarithmic ranges, every cell on the study's seed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import small_scenario

from mission.config import expand_sweep
from mission.config.grid import range_value, unit_samples


def _sampled(design: str, samples: int, ranges: dict, seed: int = 7, **sweep):
    s = small_scenario(
        seed=seed, sweep={"design": design, "samples": samples, "ranges": ranges, **sweep}
    )
    return expand_sweep(s)


def _strata(values: np.ndarray, n: int) -> list[int]:
    return sorted(np.minimum((values * n).astype(int), n - 1).tolist())


def test_list_design_sets_each_cells_fields_and_names_them_by_their_values():
    s = small_scenario(
        sweep={
            "design": "list",
            "cells": [
                {},
                {"humans.proficiency_cap": 2.0},
                {"humans.proficiency_step": 0.0, "actors.crew": 3},
            ],
        }
    )
    cells = expand_sweep(s)
    assert [c.name for c in cells] == [
        "base",
        "proficiency_cap=2.0",
        "proficiency_step=0.0__crew=3",
    ]
    assert cells[0].scenario.humans == s.humans
    assert cells[1].scenario.humans.proficiency_cap == 2.0
    assert cells[2].scenario.humans.proficiency_step == 0.0
    assert sum(a.kind == "crew" for a in cells[2].scenario.actors) == 3
    # common random numbers: every cell runs the study's seed
    assert {c.scenario.seed for c in cells} == {s.seed}


def test_lhs_is_a_latin_hypercube_reproducible_from_the_seed():
    ranges = {"humans.proficiency_step": [0.0, 0.1], "rewards.noise_sd": [0.5, 1.5]}
    cells = _sampled("lhs", 10, ranges)
    again = _sampled("lhs", 10, ranges)
    other = _sampled("lhs", 10, ranges, seed=8)
    assert [c.values for c in cells] == [c.values for c in again]
    assert [c.values for c in cells] != [c.values for c in other]
    assert [c.name for c in cells] == [f"sample-{j}" for j in range(10)]
    step = np.array([c.values["humans.proficiency_step"] for c in cells]) / 0.1
    noise = np.array([c.values["rewards.noise_sd"] for c in cells]) - 0.5
    # one point in each tenth of each range: what makes it a Latin hypercube
    assert _strata(step, 10) == list(range(10))
    assert _strata(noise, 10) == list(range(10))
    assert all(
        c.scenario.humans.proficiency_step == c.values["humans.proficiency_step"] for c in cells
    )


def test_sobol_points_are_balanced_in_every_range():
    cells = _sampled(
        "sobol", 16, {"humans.proficiency_step": [0.0, 0.2], "rewards.noise_sd": [0.0, 1.0]}
    )
    assert len(cells) == 16
    names = [c.name for c in cells]
    assert names[0] == "sample-00" and names[-1] == "sample-15"
    step = np.array([c.values["humans.proficiency_step"] for c in cells]) / 0.2
    assert _strata(step, 16) == list(range(16))


def test_whole_number_fields_take_each_whole_number_of_their_range():
    cells = _sampled("lhs", 12, {"actors.crew": [1, 4], "rewards.noise_sd": [0.1, 1.0]})
    crew = [c.values["actors.crew"] for c in cells]
    assert all(isinstance(v, int) for v in crew)
    # 12 strata over 4 whole numbers: each 3 times
    assert sorted(crew) == [1, 1, 1, 2, 2, 2, 3, 3, 3, 4, 4, 4]
    assert [sum(a.kind == "crew" for a in c.scenario.actors) for c in cells] == crew


def test_log_ranges_sample_each_decade_equally():
    cells = _sampled(
        "lhs", 9, {"humans.proficiency_cap": {"low": 1.0, "high": 1000.0, "log": True}}
    )
    caps = np.array([c.values["humans.proficiency_cap"] for c in cells])
    assert caps.min() >= 1.0 and caps.max() <= 1000.0
    decades = np.floor(np.log10(caps)).astype(int)
    assert sorted(decades.tolist()) == [0, 0, 0, 1, 1, 1, 2, 2, 2]


def test_a_grid_crossed_with_samples_repeats_the_same_points_in_each_grid_cell():
    cells = _sampled(
        "lhs",
        3,
        {"humans.proficiency_step": [0.0, 0.1]},
        grid={"humans.proficiency_cap": [None, 2.0]},
    )
    assert [c.name for c in cells] == [
        f"proficiency_cap={cap}__sample-{j}" for cap in ("null", "2.0") for j in range(3)
    ]
    first = [c.values["humans.proficiency_step"] for c in cells[:3]]
    assert first == [c.values["humans.proficiency_step"] for c in cells[3:]]
    assert [c.scenario.humans.proficiency_cap for c in cells] == [None] * 3 + [2.0] * 3


def test_range_value_maps_the_unit_interval_onto_the_range():
    assert range_value(0.0, 2.0, 4.0, False, False) == 2.0
    assert range_value(0.5, 2.0, 4.0, False, False) == 3.0
    assert range_value(0.999999, 1, 3, False, True) == 3
    assert range_value(0.0, 1, 3, False, True) == 1
    assert math.isclose(range_value(0.5, 1.0, 100.0, True, False), 10.0, rel_tol=1e-6)


@pytest.mark.parametrize("design", ["lhs", "sobol"])
def test_unit_samples_depend_on_the_seed_only(design):
    a = unit_samples(design, 2, 8, 11)
    assert np.array_equal(a, unit_samples(design, 2, 8, 11))
    assert not np.array_equal(a, unit_samples(design, 2, 8, 12))
    assert a.shape == (8, 2) and (a >= 0).all() and (a < 1).all()


def test_a_random_cd_hypercube_pairs_its_strata_with_little_correlation():
    """regimes.yaml's design: at 64 points and 4 fields a plain Latin hypercube of the
    study's seed correlates two fields by a Spearman 0.29; scipy's random-cd pairing
    keeps every stratum (one point per 64th of each field) and the correlations near 0."""
    from scipy.stats import spearmanr

    plain = unit_samples("lhs", 4, 64, 2018)
    paired = unit_samples("lhs", 4, 64, 2018, "random-cd")
    off = np.triu_indices(4, 1)
    assert np.abs(spearmanr(plain).statistic[off]).max() > 0.25
    assert np.abs(spearmanr(paired).statistic[off]).max() < 0.1
    for u in (plain, paired):  # still a Latin hypercube: each stratum once per field
        assert (np.sort(np.floor(u * 64), axis=0) == np.arange(64)[:, None]).all()
