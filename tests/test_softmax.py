"""The Boltzmann selectors: their logged probability is the closed form, never zero for a
chosen actor, and the lanes give every actor's probability for an evaluator."""

from __future__ import annotations

import numpy as np
import pytest

from policies import registry
from policies.base import Request, Setting
from policies.softmax import boltzmann, draw


def setting(n: int = 4) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * (n - 2) + ("ground",) * 2,
        subtask_names=("s0", "s1"),
        shared_features=("z0",),
        actor_features=("x0", "x1"),
        knowledge={
            "success_failure_ratio": np.arange(1.0, 2 * n + 1).reshape(n, 2),
            "informed_table": np.array([[0, 5, 1, 0], [2, 0, 0, 9]], dtype=float)[:, :n],
        },
    )


def test_boltzmann_closed_form_and_mask() -> None:
    scores = np.array([[0.0, 1.0, 2.0, 3.0]])
    p = boltzmann(scores, 0.5, None)[0]
    expected = np.exp(scores[0] / 0.5) / np.exp(scores[0] / 0.5).sum()
    np.testing.assert_allclose(p, expected, rtol=1e-14)
    masked = boltzmann(scores, 0.5, np.array([[True, False, True, False]]))[0]
    assert masked[1] == 0.0 and masked[3] == 0.0
    assert masked[0] == pytest.approx(1 / (1 + np.exp(4.0)), rel=1e-14)
    # huge scores do not overflow
    assert np.isfinite(boltzmann(np.array([[1e6, 1e6 - 1]]), 1e-3, None)).all()


def test_draw_never_picks_a_zero_mass_actor() -> None:
    p = np.array([[0.0, 1.0, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 1.0]])
    rngs = [np.random.default_rng(i) for i in range(3)]
    for _ in range(200):
        actors = draw(p, rngs)
        assert (p[np.arange(3), actors] > 0).all()


def test_softmax_table_logs_its_closed_form() -> None:
    policy = registry.make("softmax_table", {"table": "informed", "temperature": 0.25})
    policy.bind(setting(), np.random.default_rng(0))
    request = Request(0, np.zeros(1), np.zeros((4, 2)), np.ones(4, dtype=bool))
    # subtask 0's informed actor is 1 (count 5): exp(4) / (exp(4) + 3)
    top = np.exp(4.0) / (np.exp(4.0) + 3)
    seen = {}
    for _ in range(2000):
        d = policy.select(request)
        seen.setdefault(d.actor, d.probability)
        assert d.probability == pytest.approx(top if d.actor == 1 else 1 / (np.exp(4.0) + 3))
    assert set(seen) == {0, 1, 2, 3}
    p = policy.lane.probabilities_lanes(np.array([1]), np.zeros((1, 1)), np.zeros((1, 4, 2)))
    assert p[0].argmax() == 3 and p[0].sum() == pytest.approx(1.0)


def test_softmax_learns_towards_the_better_actor() -> None:
    policy = registry.make("softmax", {"temperature": 0.1})
    policy.bind(setting(2), np.random.default_rng(3))
    x = np.ones((2, 2))
    request = Request(0, np.zeros(1), x, np.ones(2, dtype=bool))
    for _ in range(200):
        d = policy.select(request)
        policy.update(request, d, 1.0 if d.actor == 1 else 0.0)
    assert policy.select(request).actor == 1


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError, match="table must be"):
        registry.make("softmax_table", {"table": "oracle"})
    policy = registry.make("softmax", {"temperature": 0.0})
    with pytest.raises(ValueError, match="temperature"):
        policy.bind(setting(), np.random.default_rng(0))
