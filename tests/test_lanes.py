"""Lanes: a block of runs in lockstep gives each run exactly its own ledger."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario

import policies
from ledger.csvtext import LedgerFormatter
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from policies.klucb import kl_upper_bounds
from policies.lanes import ScalarLanes, lanes_of
from policies.registry import make

ALL_POLICIES = [
    {"name": "random"},
    {"name": "uninformed_static"},
    {"name": "informed_static"},
    {"name": "linucb_hybrid", "alpha": 0.5},
    {"name": "linucb_hybrid", "label": "hybrid_intercept", "intercept": True},
    {"name": "linucb_disjoint"},
    {"name": "linucb_discounted"},
    {"name": "lints"},
    {"name": "epsilon_greedy"},
    {"name": "klempucb"},
    {"name": "proficiency_ucb"},
    {"name": "softmax"},
    {"name": "softmax_table"},
    {"name": "conservative_linucb"},
    {"name": "conservative_linucb", "label": "conservative_sf", "baseline": "uninformed_static"},
    {"name": "sliding_linucb", "window": 20},
    {"name": "m_ucb", "window": 10, "threshold": 1.0},
]


def test_every_policy_in_the_registry_is_exercised():
    covered = {p["name"] for p in ALL_POLICIES}
    # built-ins only: not a test's own policies, nor an installed plugin's
    builtin = {n for n in policies.names() if policies.get(n).__module__.startswith("policies.")}
    assert builtin <= covered


@pytest.mark.slow
def test_block_of_runs_equals_each_run_alone():
    scenario = small_scenario(policies=ALL_POLICIES, clock={"duration_days": 0.5})
    model = RequestModel(scenario)
    block = run_block(scenario, [0, 1, 2], model)
    for i, run in enumerate([0, 1, 2]):
        alone = run_block(scenario, [run], model)[0]
        assert LedgerFormatter().rows(block[i].columns) == LedgerFormatter().rows(alone.columns)


def test_block_order_does_not_matter():
    scenario = small_scenario(policies=ALL_POLICIES[3:5] + ALL_POLICIES[-1:])
    model = RequestModel(scenario)
    forward = run_block(scenario, [0, 1, 2, 3], model)
    backward = run_block(scenario, [3, 2, 1, 0], model)
    for a, b in zip(forward, reversed(backward), strict=True):
        assert LedgerFormatter().rows(a.columns) == LedgerFormatter().rows(b.columns)


@pytest.mark.slow
def test_native_lanes_match_scalar_lanes_on_a_random_stream():
    """Each native lane implementation against R ordinary selectors, bit for bit."""
    rng = np.random.default_rng(3)
    R, n, k, d, S, steps = 5, 4, 2, 4, 3, 300
    scenario = small_scenario(actors={"crew": 2, "ground": 2}, subtasks=S)
    setting = RequestModel(scenario).setting(
        {"success_failure_ratio": rng.random((n, S)), "informed_table": rng.random((S, n))}
    )
    for spec in (
        {"name": "linucb_hybrid"},
        {"name": "klempucb", "reward_max": 1.0},
        {"name": "random"},
        {"name": "lints", "intercept": True},
        {"name": "epsilon_greedy", "epsilon": 0.3},
        {"name": "softmax", "temperature": 0.5},
        {"name": "softmax_table", "table": "sf_ratio"},
        {"name": "conservative_linucb", "alpha": 0.5, "beta": 0.5},
    ):
        template = make(spec["name"], {k_: v for k_, v in spec.items() if k_ != "name"})
        native = lanes_of(
            template, [setting] * R, [np.random.default_rng([7, r]) for r in range(R)]
        )
        scalar = ScalarLanes(
            template, [setting] * R, [np.random.default_rng([7, r]) for r in range(R)]
        )
        for e in range(steps):
            j = rng.integers(S, size=R)
            z = rng.random((R, k))
            X = rng.random((R, n, d))
            available = None
            if e % 3 == 0:  # every third step, some actors are busy
                available = rng.random((R, n)) < 0.6
                available[np.arange(R), rng.integers(n, size=R)] = True
            a1, p1 = native.select_lanes(j, z, X, e, 0.0, available)
            a2, p2 = scalar.select_lanes(j, z, X, e, 0.0, available)
            np.testing.assert_array_equal(a1, a2)
            np.testing.assert_array_equal(p1, p2)
            rewards = rng.random(R) * 1.2
            native.update_lanes(j, z, X, a1, rewards)
            scalar.update_lanes(j, z, X, a2, rewards)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kl_bounds_are_row_independent_and_blind_to_empty_bins(seed):
    rng = np.random.default_rng(seed)
    v = np.append((np.arange(20) + 0.5) / 20, 1.0)
    counts = rng.integers(0, 4, size=(30, 21)) * (rng.random((30, 21)) < 0.3)
    counts[:, -1] = 0
    counts[counts.sum(axis=1) == 0, 0] = 1
    P = counts / counts.sum(axis=1, keepdims=True)
    eps = rng.uniform(0.01, 2.0, size=30)
    U_all, mu_all = kl_upper_bounds(P, v, eps)
    for i in range(30):
        U_one, mu_one = kl_upper_bounds(P[i : i + 1], v, eps[i : i + 1])
        assert U_one[0] == U_all[i]
        assert (np.isnan(mu_one[0]) and np.isnan(mu_all[i])) or mu_one[0] == mu_all[i]


def test_iter_block_assembles_each_run_only_when_asked(monkeypatch):
    """A caller that formats and drops each run holds one run's columns at a time."""
    import mission.engine.lockstep as lockstep

    scenario = small_scenario(clock={"duration_days": 0.5})
    model = RequestModel(scenario)
    whole = run_block(scenario, [0, 1, 2], model)
    assembled = []
    real = lockstep.assemble

    def counting(scenario, model, run, seed, rows):
        assembled.append(run)
        return real(scenario, model, run, seed, rows)

    monkeypatch.setattr(lockstep, "assemble", counting)
    results = lockstep.iter_block(scenario, [0, 1, 2], model)
    first = next(results)
    assert assembled == [0]
    rest = list(results)
    assert assembled == [0, 1, 2]
    formatter = LedgerFormatter()
    for got, want in zip([first, *rest], whole, strict=True):
        assert formatter.rows(got.columns) == formatter.rows(want.columns)
