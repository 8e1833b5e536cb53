"""LinUCB against literal transcriptions of Li et al. 2010, Algorithms 1 and 2."""

from __future__ import annotations

import numpy as np
import pytest

from policies.base import Decision, Request, Setting
from policies.linucb import LinUCBDisjoint, LinUCBHybrid


def make_setting(n: int, k: int, d: int, n_subtasks: int = 1) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=tuple(f"s{j}" for j in range(n_subtasks)),
        shared_features=tuple(f"z{i}" for i in range(k)),
        actor_features=tuple(f"x{i}" for i in range(d)),
    )


class LiteralHybrid:
    """Algorithm 2 of Li et al. 2010, line by line, with explicit inverses."""

    def __init__(self, n: int, k: int, d: int, alpha: float) -> None:
        self.alpha = alpha
        self.A0 = np.eye(k)
        self.b0 = np.zeros(k)
        self.A = [np.eye(d) for _ in range(n)]
        self.B = [np.zeros((d, k)) for _ in range(n)]
        self.b = [np.zeros(d) for _ in range(n)]

    def scores(self, z: np.ndarray, X: np.ndarray) -> np.ndarray:
        A0inv = np.linalg.inv(self.A0)
        beta = A0inv @ self.b0
        p = []
        for a, x in enumerate(X):
            Ainv = np.linalg.inv(self.A[a])
            B = self.B[a]
            theta = Ainv @ (self.b[a] - B @ beta)
            s = (
                z @ A0inv @ z
                - 2 * z @ A0inv @ B.T @ Ainv @ x
                + x @ Ainv @ x
                + x @ Ainv @ B @ A0inv @ B.T @ Ainv @ x
            )
            p.append(z @ beta + x @ theta + self.alpha * np.sqrt(s))
        return np.array(p)

    def update(self, a: int, z: np.ndarray, x: np.ndarray, r: float) -> None:
        Ainv = np.linalg.inv(self.A[a])
        self.A0 += self.B[a].T @ Ainv @ self.B[a]
        self.b0 += self.B[a].T @ Ainv @ self.b[a]
        self.A[a] += np.outer(x, x)
        self.B[a] += np.outer(x, z)
        self.b[a] += r * x
        Ainv = np.linalg.inv(self.A[a])
        self.A0 += np.outer(z, z) - self.B[a].T @ Ainv @ self.B[a]
        self.b0 += r * z - self.B[a].T @ Ainv @ self.b[a]


def random_stream(seed: int, steps: int, n: int, k: int, d: int):
    """Requests and a reward function from a planted hybrid linear model."""
    rng = np.random.default_rng(seed)
    beta = rng.normal(size=k)
    theta = rng.normal(size=(n, d))
    for t in range(steps):
        z = rng.normal(size=k)
        X = rng.normal(size=(n, d))
        noise = rng.normal(scale=0.1, size=n)
        rewards = z @ beta + np.einsum("nd,nd->n", X, theta) + noise
        yield Request(0, z, X, np.ones(n, dtype=bool), event=t), rewards


@pytest.mark.parametrize(("k", "steps"), [(2, 2000), (1, 300), (3, 300)])
@pytest.mark.slow
def test_hybrid_matches_literal_algorithm_2(k: int, steps: int) -> None:
    # k = 2 is the study's case; k = 1 and 3 take the other A0 inversion paths
    n, d = 5, 4
    policy = LinUCBHybrid(alpha=0.7)
    policy.bind(make_setting(n, k, d), np.random.default_rng(0))
    literal = LiteralHybrid(n, k, d, alpha=0.7)
    for request, rewards in random_stream(1, steps, n, k, d):
        decision = policy.select(request)
        expected = literal.scores(request.z, request.contexts)
        # rank-one updates vs explicit inverses: agree to rounding (rtol 1e-9)
        np.testing.assert_allclose(policy.last_scores, expected, rtol=1e-9, atol=1e-12)
        assert decision.actor == int(np.argmax(expected))
        assert decision.probability == 1.0
        a = decision.actor
        policy.update(request, decision, rewards[a])
        literal.update(a, request.z, request.contexts[a], rewards[a])


def test_disjoint_matches_literal_algorithm_1() -> None:
    n, d, alpha = 4, 3, 1.3
    policy = LinUCBDisjoint(alpha=alpha, intercept=True)
    policy.bind(make_setting(n, 0, d), np.random.default_rng(0))
    A = [np.eye(d + 1) for _ in range(n)]
    b = [np.zeros(d + 1) for _ in range(n)]
    for request, rewards in random_stream(2, 500, n, 0, d):
        decision = policy.select(request)
        X = np.hstack([request.contexts, np.ones((n, 1))])
        expected = []
        for a in range(n):
            Ainv = np.linalg.inv(A[a])
            expected.append(X[a] @ Ainv @ b[a] + alpha * np.sqrt(X[a] @ Ainv @ X[a]))
        np.testing.assert_allclose(policy.last_scores, expected, rtol=1e-9, atol=1e-12)
        a = decision.actor
        policy.update(request, decision, rewards[a])
        A[a] += np.outer(X[a], X[a])
        b[a] += rewards[a] * X[a]


@pytest.mark.parametrize("intercept", [False, True])
@pytest.mark.slow
def test_hybrid_without_shared_features_is_disjoint(intercept: bool) -> None:
    n, d = 5, 4
    hybrid = LinUCBHybrid(intercept=intercept)
    disjoint = LinUCBDisjoint(intercept=intercept)
    setting = make_setting(n, 0, d)
    hybrid.bind(setting, np.random.default_rng(0))
    disjoint.bind(setting, np.random.default_rng(0))
    choices = []
    for request, rewards in random_stream(3, 1000, n, 0, d):
        h, dj = hybrid.select(request), disjoint.select(request)
        assert h.actor == dj.actor
        # same model when k = 0; only the order of floating-point operations differs
        np.testing.assert_allclose(hybrid.last_scores, disjoint.last_scores, rtol=1e-9)
        choices.append(h.actor)
        hybrid.update(request, h, rewards[h.actor])
        disjoint.update(request, dj, rewards[dj.actor])
    assert len(set(choices)) > 1  # the stream does exercise more than one arm


def test_one_bandit_per_subtask() -> None:
    n, k, d = 3, 2, 2
    policy = LinUCBHybrid()
    policy.bind(make_setting(n, k, d, n_subtasks=2), np.random.default_rng(0))
    z, X = np.ones(k), np.ones((n, d))
    request = Request(0, z, X, np.ones(n, dtype=bool))
    for _ in range(5):
        policy.update(request, Decision(1), 3.0)
    policy.select(request)
    trained = policy.last_scores.copy()
    policy.select(Request(1, z, X, np.ones(n, dtype=bool)))
    # subtask 1 has seen nothing: all its actors score alike
    assert np.ptp(policy.last_scores) == 0.0
    assert np.argmax(trained) == 1
