"""Invariants under random scenarios (hypothesis): one actor per event, regret >= 0,
cumulative regret non-decreasing, reward = benefit / cost, rows = events x policies x
runs, and the same seed gives the same ledger (whatever the number of workers)."""

from __future__ import annotations

import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mission.config import CREW_LOCATIONS, Scenario
from mission.study import run_study
from policies import registry

# every registered policy (test-only ones are named with a leading underscore)
POLICIES = [n for n in registry.names() if not n.startswith("_")]

# Failure modes covered. Task mode (`failures.mode: tasks`) needs a `tasks:` block
# (mission.config.Tasks) and has different event semantics (events are the
# failures the plans produce, not a fixed grid), so EXPECTED_EVENTS below would
# need its own count. To add it: put "tasks" here, draw a tasks block in
# `scenarios()` for that mode, and count events per (run, policy) from the ledger.
FAILURE_MODES = ["periodic"]


@st.composite
def transition_rows(draw) -> dict[str, dict[str, float]]:
    table = {}
    for row in CREW_LOCATIONS:
        weights = draw(st.lists(st.integers(0, 50), min_size=3, max_size=3))
        if sum(weights) == 0:
            weights = [0, 0, 0]
            weights[CREW_LOCATIONS.index(row)] = 1  # an absorbing row is a valid row
        probs = [w / sum(weights) for w in weights]
        probs[-1] = max(0.0, 1.0 - probs[0] - probs[1])  # exact row sum, within tolerance
        table[row] = dict(zip(CREW_LOCATIONS, probs, strict=True))
    return table


@st.composite
def scenarios(draw) -> dict:
    crew = draw(st.integers(0, 3))
    ground = draw(st.integers(0 if crew else 1, 3))
    mode = draw(st.sampled_from(FAILURE_MODES))
    data = {
        "name": "hypothesis",
        "clock": {"duration_days": draw(st.floats(0.05, 0.3))},
        "actors": {"crew": crew, "ground": ground},
        "subtasks": draw(st.integers(1, 4)),
        "crew": {
            "transitions": draw(transition_rows()),
            "initial_location": draw(st.sampled_from(CREW_LOCATIONS)),
        },
        "humans": {"proficiency_step": draw(st.sampled_from([0.0, 0.1, 0.5]))},
        "rewards": {
            "noise_sd": draw(st.sampled_from([0.0, 0.05])),
            "population_seed": draw(st.integers(0, 1000)),
        },
        "failures": {
            "mode": mode,
            "every_ticks": draw(st.integers(1, 6)),
            "robots": [f"R{i}" for i in range(draw(st.integers(1, 3)))],
        },
        "policies": draw(st.lists(st.sampled_from(POLICIES), min_size=1, max_size=4, unique=True)),
        "runs": draw(st.integers(1, 3)),
        "seed": draw(st.integers(0, 2**31)),
    }
    return data


def expected_events(s: Scenario) -> int:
    """Study mode (model-spec section 4): every robot fails every `every_ticks`,
    the first after one period, through the end of the mission."""
    c = s.clock
    ticks = int(round(c.duration_days * c.hours_per_day * 60.0 / c.tick_minutes))
    return (ticks // s.failures.every_ticks) * len(s.failures.robots)


@pytest.mark.slow
@settings(
    max_examples=25,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(scenarios())
def test_ledger_invariants(data: dict):
    scenario = Scenario.from_dict(data)
    with tempfile.TemporaryDirectory() as tmp:
        out_a, out_b = Path(tmp) / "a", Path(tmp) / "b"
        assert run_study(scenario, out_a, jobs=1).ok
        ledger = pd.read_csv(out_a / "ledger.csv")

        n_events = expected_events(scenario)
        n_policies = len(scenario.policies)
        assert len(ledger) == n_events * n_policies * scenario.runs

        # exactly one row (one actor) per event, for every run and policy
        assert ledger["actor"].notna().all()
        assert set(ledger["actor"]) <= set(scenario.actor_names)
        assert set(ledger["oracle_actor"]) <= set(scenario.actor_names)
        for (run, policy), group in ledger.groupby(["run", "policy"], sort=False):
            assert list(group["event"]) == list(range(n_events)), (run, policy)
        assert not ledger.duplicated(["run", "policy", "event"]).any()
        assert set(ledger["policy"]) == set(scenario.policy_labels)
        assert sorted(set(ledger["run"])) == list(range(scenario.runs))

        # regret against the oracle
        assert (ledger["regret"] >= 0).all()
        assert (ledger["oracle_reward"] >= ledger["reward"]).all()
        # the ledger keeps 10 significant digits of each value, so the difference of
        # two rounded values is exact only to 1e-10 of the operands, not of the result
        scale = ledger["oracle_reward"].abs() + ledger["reward"].abs()
        gap = (ledger["regret"] - (ledger["oracle_reward"] - ledger["reward"])).abs()
        assert (gap <= 1e-9 * scale + 1e-12).all()
        for _, group in ledger.groupby(["run", "policy"], sort=False):
            cum = group["cum_regret"].to_numpy()
            assert (np.diff(cum) >= 0).all()
            np.testing.assert_allclose(cum, np.cumsum(group["regret"]), rtol=1e-7, atol=1e-8)

        # reward model: reward = benefit / cost, cost positive
        assert (ledger["cost"] > 0).all()
        np.testing.assert_allclose(
            ledger["reward"], ledger["benefit"] / ledger["cost"], rtol=1e-8, atol=1e-12
        )
        if scenario.rewards.noise_sd == 0:
            np.testing.assert_array_equal(ledger["observed_reward"], ledger["reward"])
        assert ((ledger["probability"] > 0) & (ledger["probability"] <= 1)).all()

        # same scenario and seed, other worker count: the same bytes
        assert run_study(scenario, out_b, jobs=2).ok
        assert (out_a / "ledger.csv").read_bytes() == (out_b / "ledger.csv").read_bytes()


def test_different_seed_changes_the_ledger(tmp_path):
    """Guards the determinism check above against a ledger that ignores the seed."""
    base = {
        "name": "seeded",
        "clock": {"duration_days": 0.1},
        "actors": {"crew": 2, "ground": 1},
        "policies": ["random"],
        "runs": 1,
    }
    run_study(Scenario.from_dict({**base, "seed": 1}), tmp_path / "a", jobs=1)
    run_study(Scenario.from_dict({**base, "seed": 2}), tmp_path / "b", jobs=1)
    assert (tmp_path / "a" / "ledger.csv").read_bytes() != (
        tmp_path / "b" / "ledger.csv"
    ).read_bytes()
