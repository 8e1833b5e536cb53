"""KL-empirical UCB: the dual solver against brute force, and the policy on Bernoulli arms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from policies.base import Decision, Request, Setting
from policies.klucb import KLEmpUCB, kl_upper_bound, kl_upper_bounds


def brute_force(p: np.ndarray, v: np.ndarray, eps: float) -> float:
    """max q.v s.t. KL(p||q) <= eps over the simplex, by SLSQP from several starts."""
    K = len(v)
    mask = p > 0

    def kl(q: np.ndarray) -> float:
        return float(np.sum(p[mask] * np.log(p[mask] / q[mask])))

    best = -np.inf
    starts = [0.5 * p + 0.5 / K, np.full(K, 1.0 / K), 0.5 * p + 0.5 * np.eye(K)[-1]]
    for q0 in starts:
        res = minimize(
            lambda q: -q @ v,
            q0,
            method="SLSQP",
            bounds=[(1e-15, 1.0)] * K,
            constraints=[
                {"type": "eq", "fun": lambda q: q.sum() - 1.0},
                {"type": "ineq", "fun": lambda q: eps - kl(q)},
            ],
            options={"ftol": 1e-15, "maxiter": 1000},
        )
        if kl(res.x) <= eps + 1e-9 and abs(res.x.sum() - 1.0) < 1e-9:
            best = max(best, -res.fun)
    return best


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    K = int(rng.integers(4, 7))
    v = np.sort(rng.uniform(0.0, 2.5, K))
    v[-1] = 2.5
    p = rng.dirichlet(np.ones(K))
    if rng.random() < 0.5:
        p[-1] = 0.0  # the boundary case of the dual: no mass on the maximum
    if rng.random() < 0.3:
        p[rng.integers(K - 1)] = 0.0
    return v, p / p.sum(), float(rng.choice([0.005, 0.05, 0.3, 1.0, 3.0]))


def test_index_matches_brute_force() -> None:
    rng = np.random.default_rng(20130601)
    boundary_seen = interior_seen = 0
    for _ in range(30):
        v, p, eps = random_case(rng)
        U = kl_upper_bound(p, v, eps)
        _, mu = kl_upper_bounds(p[None, :], v, np.array([eps]))
        boundary_seen += int(np.isnan(mu[0]))
        interior_seen += int(not np.isnan(mu[0]))
        # SLSQP is accurate to ~1e-9 here; the dual solver to ~1e-12
        assert abs(U - brute_force(p, v, eps)) < 1e-6
    assert boundary_seen > 3 and interior_seen > 3  # both regimes were exercised


def test_closed_form_cases() -> None:
    v = np.array([0.0, 1.0, 2.0])
    # point mass below M: all spare mass moves to M, U = M - (M - v) e^-eps
    assert kl_upper_bound(np.array([0.0, 1.0, 0.0]), v, 0.5) == pytest.approx(2.0 - np.exp(-0.5))
    assert kl_upper_bound(np.array([0.0, 0.0, 1.0]), v, 0.5) == 2.0
    p = np.array([0.2, 0.5, 0.3])
    assert kl_upper_bound(p, v, 0.0) == pytest.approx(p @ v)
    # monotone in the radius, below M
    bounds = [kl_upper_bound(p, v, e) for e in (0.01, 0.1, 1.0, 10.0)]
    assert np.all(np.diff(bounds) > 0) and bounds[-1] < 2.0


def test_warm_started_solver_agrees_with_cold() -> None:
    rng = np.random.default_rng(7)
    v = np.append((np.arange(50) + 0.5) * 0.05, 2.5)
    P = rng.dirichlet(np.full(51, 0.3), size=30)
    P[:, -1] = 0.0
    P /= P.sum(axis=1, keepdims=True)
    eps = rng.uniform(0.001, 2.0, 30)
    U, mu = kl_upper_bounds(P, v, eps)
    for factor in (0.5, 0.999, 1.001, 3.0):
        warm, _ = kl_upper_bounds(P, v, eps * factor, mu_start=mu)
        cold, _ = kl_upper_bounds(P, v, eps * factor)
        np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-10)


def setting(n: int) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0", "s1"),
        shared_features=("z0",),
        actor_features=("x0",),
    )


def test_bernoulli_arms_best_arm_dominates() -> None:
    means = np.array([0.2, 0.45, 0.8, 0.5])
    policy = KLEmpUCB(reward_max=1.0)
    policy.bind(setting(len(means)), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    available = np.ones(len(means), dtype=bool)
    chosen = []
    for t in range(3000):
        request = Request(0, np.zeros(1), np.zeros((len(means), 1)), available, event=t)
        decision = policy.select(request)
        assert decision.probability == 1.0
        reward = float(rng.random() < means[decision.actor])
        policy.update(request, decision, reward)
        chosen.append(decision.actor)
    chosen = np.array(chosen)
    assert sorted(chosen[: len(means)]) == list(range(len(means)))  # each untried arm first
    # c = 5 explores a lot; still the best arm dominates the end of the run
    assert np.mean(chosen[-500:] == 2) > 0.8
    assert np.mean(chosen[:500] == 2) < np.mean(chosen[-500:] == 2)


def test_index_matches_definition_and_discretisation() -> None:
    policy = KLEmpUCB(c=2.0, reward_max=2.5, bins=5)
    policy.bind(setting(2), np.random.default_rng(0))
    available = np.ones(2, dtype=bool)
    request = Request(1, np.zeros(1), np.zeros((2, 1)), available)
    for r in (-1.0, 0.1, 0.6, 2.5, 7.0, 1.3):  # clipped to [0, 2.5], bins of width 0.5
        policy.update(request, Decision(0), r)
    policy.update(request, Decision(1), 1.0)
    np.testing.assert_array_equal(policy.counts[1, 0], [2, 1, 1, 0, 2, 0])
    np.testing.assert_allclose(policy.support, [0.25, 0.75, 1.25, 1.75, 2.25, 2.5])
    policy.select(request)
    t = 8  # 7 rewards told, plus one
    p = policy.counts[1, 0] / 6
    expected = kl_upper_bound(p, policy.support, 2.0 * np.log(t) / 6)
    assert policy.last_scores[0] == pytest.approx(expected, abs=1e-10)
    # the other subtask bandit has learnt nothing: untried actors first
    assert policy.select(Request(0, np.zeros(1), np.zeros((2, 1)), available)).actor == 0
