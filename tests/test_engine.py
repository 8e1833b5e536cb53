"""Runs: common random numbers, determinism, the two engines, informed_static."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import small_scenario
from live_reads import live_tape

from mission import run_frames
from mission.engine.choose import run_engine
from mission.engine.lockstep import simulate_block
from mission.engine.model import EventArrays, RequestModel, build_tape
from mission.study import run_study
from mission.world import World, run_seed, simulate_world, study_mode_failures
from policies.base import BaseSelector, Decision
from policies.registry import register


@register("test_recorder")
class Recorder(BaseSelector):
    """Chooses by a fixed rotation and records every request it sees (test only).

    Parameters:
        offset: shift of the rotation, so that two recorders choose differently.
    """

    seen: list = []

    def __init__(self, offset: int = 0):
        self.offset = offset

    def bind(self, setting, rng):
        super().bind(setting, rng)
        Recorder.seen.append([])

    def select(self, request):
        Recorder.seen[-1].append(
            (request.subtask, request.z.copy(), request.contexts.copy(), request.hours)
        )
        available = np.flatnonzero(request.available)
        return Decision(int(available[(request.event + self.offset) % len(available)]))


def test_two_policies_in_one_run_face_the_same_world():
    Recorder.seen = []
    scenario = small_scenario(
        policies=[
            {"name": "test_recorder", "label": "a"},
            {"name": "test_recorder", "label": "b", "offset": 1},
        ]
    )
    run_engine(scenario, 0)
    first, second = Recorder.seen
    assert len(first) == len(second) > 50
    for (j1, z1, x1, h1), (j2, z2, x2, h2) in zip(first, second, strict=True):
        assert j1 == j2 and h1 == h2  # same failure stream
        np.testing.assert_array_equal(z1, z2)
        np.testing.assert_array_equal(x1, x2)  # same locations, meals, stress for every actor


def test_world_depends_on_the_run_seed_only():
    scenario = small_scenario()
    seed = run_seed(scenario.seed, 1)

    def histories(seed: int) -> list:
        world = World(scenario, seed)
        world.run_until(2000)
        return world.histories()

    a, b, c = histories(seed), histories(seed), histories(run_seed(scenario.seed, 2))
    for ha, hb in zip(a, b, strict=True):
        np.testing.assert_array_equal(ha.location_ticks, hb.location_ticks)
        np.testing.assert_array_equal(ha.meal_ticks, hb.meal_ticks)
        np.testing.assert_array_equal(ha.stress_ticks, hb.stress_ticks)
    assert any(
        len(ha.meal_ticks) != len(hc.meal_ticks) or (ha.meal_ticks != hc.meal_ticks).any()
        for ha, hc in zip(a, c, strict=True)
    )


def test_study_mode_runs_on_the_calendar_and_reads_requests_as_they_are_raised():
    scenario = small_scenario(
        policies=[{"name": "random"}, {"name": "informed_static"}, {"name": "uninformed_static"}],
        rewards={"noise_sd": 0.01},
        failures={"robots": ["R1", "R2"], "every_ticks": 2},
        context={"actor": ["stress", "loc_eva", "asleep", "is_crew", "time_awake"]},
    )
    model = RequestModel(scenario)
    block = simulate_block(scenario, model, [0, 1])
    for i, seed in enumerate(block.seeds):
        # the robots raised their failures on the calendar: every 2 ticks, R1 then R2
        ticks, robots, types = study_mode_failures(scenario, seed)
        np.testing.assert_array_equal(block.ticks, ticks)
        np.testing.assert_array_equal(block.robots, robots)
        np.testing.assert_array_equal(block.types[i], types)
        live = live_tape(scenario, model, seed)
        tape = block.run_tape(i)
        for field in EventArrays.__slots__:
            np.testing.assert_array_equal(getattr(tape, field), getattr(live, field), field)


@pytest.mark.slow
def test_same_seed_same_ledger_with_one_and_two_workers(tmp_path):
    scenario = small_scenario(runs=4)
    run_study(scenario, tmp_path / "one", jobs=1)
    run_study(scenario, tmp_path / "two", jobs=2)
    one = (tmp_path / "one" / "ledger.csv").read_bytes()
    two = (tmp_path / "two" / "ledger.csv").read_bytes()
    assert one == two
    other = small_scenario(runs=4, seed=8)
    run_study(other, tmp_path / "other", jobs=1)
    assert (tmp_path / "other" / "ledger.csv").read_bytes() != one


def test_ledger_loads_in_one_call_with_documented_columns(tmp_path):
    scenario = small_scenario(runs=2)
    run_study(scenario, tmp_path, jobs=1)
    df = pd.read_csv(tmp_path / "ledger.csv")
    doc = (Path(__file__).parents[1] / "docs" / "ledger.md").read_text()
    for column in df.columns:
        stem = column.split("_")[0] + "_" if column.startswith(("z_", "x_")) else column
        assert f"`{stem}" in doc, f"column {column} is not documented in docs/ledger.md"
    events = len(study_mode_failures(scenario, run_seed(scenario.seed, 0))[0])
    assert len(df) == events * len(scenario.policies) * scenario.runs
    assert (df.groupby(["run", "policy", "event"]).size() == 1).all()  # one actor per event
    assert (df["regret"] >= 0).all()
    np.testing.assert_allclose(df["reward"], df["benefit"] / df["cost"], rtol=1e-8)


def _omniscient_counts(scenario, run):
    """The informed table, transcribed from model-spec section 6 independently."""
    model = RequestModel(scenario)
    seed = run_seed(scenario.seed, run)
    ticks, _, types = study_mode_failures(scenario, seed)
    tape = build_tape(model, simulate_world(scenario, seed).histories(), ticks, types)
    proficiency = np.ones((model.n_actors, model.n_subtasks))
    counts = np.zeros((model.n_subtasks, model.n_actors), dtype=int)
    for e, j in enumerate(types):
        rewards = tape.base[e] * proficiency[:, j] / tape.cost[e]
        best = int(np.argmax(rewards))
        counts[j, best] += 1
        proficiency[best, j] += scenario.humans.proficiency_step
    return counts


def test_informed_static_uses_the_most_often_best_actor_of_the_omniscient_pass():
    scenario = small_scenario(policies=[{"name": "informed_static"}], clock={"duration_days": 1.0})
    for run in range(2):
        counts = _omniscient_counts(scenario, run)
        df = run_frames.frame(run_engine(scenario, run).columns)
        chosen = df.groupby("subtask", observed=True)["actor"].agg(lambda s: set(s))
        for j, name in enumerate(scenario.subtask_names):
            if name in chosen.index:
                assert chosen[name] == {scenario.actor_names[int(np.argmax(counts[j]))]}


def test_uninformed_static_uses_the_best_success_failure_ratio():
    scenario = small_scenario(policies=[{"name": "uninformed_static"}])
    model = RequestModel(scenario)
    ratio = model.population.success_failure_ratio
    df = run_frames.frame(run_engine(scenario, 0, model).columns)
    for j, name in enumerate(scenario.subtask_names):
        picked = set(df.loc[df["subtask"] == name, "actor"])
        assert picked <= {scenario.actor_names[int(np.argmax(ratio[:, j]))]}
