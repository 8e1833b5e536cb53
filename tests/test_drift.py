"""Drifting humans: the hidden reward weights move; the baseline does not."""

from __future__ import annotations

import math

import numpy as np
import pytest
from conftest import small_scenario
from live_reads import live_tape

from ledger.csvtext import LedgerFormatter
from mission import run_frames
from mission.drift import DriftPath
from mission.engine.choose import run_engine
from mission.engine.lockstep import simulate_block
from mission.engine.model import RequestModel
from mission.rewards import draw_population


def test_zero_drift_gives_the_baseline_ledger_through_the_drift_path():
    # sd 0 and no steps runs the per-event weights code and must change nothing
    plain = small_scenario()
    still = small_scenario(drift={"sd_per_sol": 0.0})
    for run in (0, 1):
        a = LedgerFormatter().rows(run_engine(plain, run).columns)
        assert a == LedgerFormatter().rows(run_engine(still, run).columns)


def test_step_scales_one_actor_from_its_sol():
    scenario = small_scenario(
        clock={"duration_days": 2.0},
        drift={"steps": [{"sol": 1.0, "actor": "Crew-2", "change": "scale", "scale": 0.25}]},
    )
    pop = draw_population(scenario)
    path = DriftPath(scenario, pop, seed=5)
    tps = scenario.clock.ticks_per_hour * scenario.clock.hours_per_day
    types = np.array([0, 1, 2])
    before = path.weights(np.full(3, tps - 1), types)
    after = path.weights(np.full(3, tps + 1), types)
    want = pop.weights[:, types, :].transpose(1, 0, 2)
    np.testing.assert_array_equal(before, want)
    np.testing.assert_allclose(after[:, 1], want[:, 1] * 0.25)
    np.testing.assert_array_equal(after[:, [0, 2, 3]], want[:, [0, 2, 3]])


def test_injured_actor_earns_nothing_after_the_step():
    scenario = small_scenario(
        clock={"duration_days": 1.0},
        drift={"steps": [{"sol": 0.5, "actor": "Crew-1", "scale": 0.0}]},
        policies=["random"],
    )
    f = run_frames.frame(run_engine(scenario, 0).columns)
    mine = f[f["actor"].astype(str) == "Crew-1"]
    half = 0.5 * scenario.clock.hours_per_day
    assert (mine.loc[mine["hours"] >= half, "benefit"] == 0).all()
    assert (mine.loc[mine["hours"] < half, "benefit"] > 0).all()
    assert (f.loc[f["actor"].astype(str) != "Crew-1", "benefit"] > 0).all()


def test_redraw_replaces_the_weights():
    scenario = small_scenario(
        drift={"steps": [{"sol": 0.1, "actor": "Ground-1", "change": "redraw"}]}
    )
    pop = draw_population(scenario)
    path = DriftPath(scenario, pop, seed=5)
    np.testing.assert_array_equal(path.grid[0], pop.weights)
    last = path.grid[-1]
    assert not np.allclose(last[2], pop.weights[2])
    np.testing.assert_array_equal(last[[0, 1, 3]], pop.weights[[0, 1, 3]])


def test_random_walk_scale_per_sol():
    sd = 0.02
    scenario = small_scenario(
        clock={"duration_days": 7.0}, drift={"sd_per_sol": sd, "step_hours": 1.0}
    )
    pop = draw_population(scenario)
    grid = DriftPath(scenario, pop, seed=3).grid
    steps = np.diff(grid, axis=0)
    inside = (grid[1:] > 0) & (grid[1:] < 1) & (grid[:-1] > 0) & (grid[:-1] < 1)
    per_step = sd * math.sqrt(1.0 / scenario.clock.hours_per_day)
    assert steps[inside].std() == pytest.approx(per_step, rel=0.05)
    assert abs(steps[inside].mean()) < 3 * per_step / math.sqrt(inside.sum())
    assert grid.min() >= 0 and grid.max() <= 1
    # the same seed gives the same path; another seed another
    np.testing.assert_array_equal(grid, DriftPath(scenario, pop, seed=3).grid)
    assert not np.array_equal(grid, DriftPath(scenario, pop, seed=4).grid)


def test_drift_is_read_alike_from_histories_and_live():
    scenario = small_scenario(
        drift={"sd_per_sol": 0.3, "steps": [{"sol": 0.1, "actor": "Crew-1", "change": "redraw"}]}
    )
    model = RequestModel(scenario)
    block = simulate_block(scenario, model, [0])
    live = live_tape(scenario, model, block.seeds[0])
    np.testing.assert_array_equal(block.run_tape(0).base, live.base)
    a = LedgerFormatter().rows(run_engine(scenario, 0).columns)
    assert a != LedgerFormatter().rows(run_engine(small_scenario(), 0).columns)


def test_drift_reaches_task_mode():
    task = {
        "failures": {"mode": "tasks", "robots": ["R1"]},
        "tasks": {"default": {"queue": ["navigate"]}},
        "policies": ["random"],
    }
    scale0 = {
        "steps": [
            {"sol": 0.0, "actor": a, "scale": 0.0}
            for a in ("Crew-1", "Crew-2", "Ground-1", "Ground-2")
        ]
    }
    f = run_frames.frame(run_engine(small_scenario(**task, drift=scale0), 0).columns)
    assert len(f) > 0 and (f["benefit"] == 0).all()


def test_drift_step_needs_a_known_actor():
    from mission.config import ScenarioError

    with pytest.raises(ScenarioError, match="unknown actor 'Nobody'"):
        small_scenario(drift={"steps": [{"sol": 1, "actor": "Nobody"}]})
