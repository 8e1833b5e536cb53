"""Hybrid LinUCB's lanes (policies.linucb.HybridLanes): the ridge prior, lanes that do
not depend on the block they run in, and wide feature vectors against Algorithm 2."""

from __future__ import annotations

import numpy as np
import pytest
from test_linucb import LiteralHybrid, make_setting, random_stream

from policies.base import Setting
from policies.linucb import HybridLanes, LinUCBHybrid

ACTOR_FEATURES = ("time_awake", "time_in_location", "time_since_food", "stress", "asleep")


def _setting(n: int, k: int, d: int) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0", "s1", "s2"),
        shared_features=("season", "light")[:k],
        actor_features=ACTOR_FEATURES[:d],
        knowledge={},
    )


@pytest.mark.parametrize("lam", [0.25, 1.0, 4.0])
def test_ridge_strength_known_answer_before_any_update(lam: float) -> None:
    # with A0 = lambda I and A_a = lambda I, nothing learnt: the mean is 0 and the
    # variance term is (|z|^2 + |x|^2) / lambda, so the score is alpha * that ** 0.5
    lane = HybridLanes(_setting(3, 2, 4), 2, 0.7, False, lam)
    z = np.array([[0.5, -1.0], [2.0, 0.0]])
    contexts = np.arange(24, dtype=float).reshape(2, 3, 4) / 10.0
    scores = lane.scores(np.array([0, 2]), z, contexts)
    expected = 0.7 * np.sqrt(((z**2).sum(-1)[:, None] + (contexts**2).sum(-1)) / lam)
    np.testing.assert_allclose(scores, expected, rtol=1e-12)


def test_the_hybrid_policy_hands_its_ridge_to_its_lanes() -> None:
    policy = LinUCBHybrid(lambda_=2.5)
    lanes = policy.lanes([_setting(3, 2, 4)], [np.random.default_rng(0)])
    assert float(lanes.A0inv.max()) == 1 / 2.5 and float(lanes.Ainv.max()) == 1 / 2.5


def _wide(n: int, k: int, d: int) -> Setting:
    return make_setting(n, k, d, n_subtasks=2)


@pytest.mark.parametrize(
    ("n", "k", "d", "intercept"),
    [(4, 2, 4, False), (4, 2, 9, True), (4, 9, 3, False), (1, 2, 12, False), (3, 10, 12, True)],
)
def test_a_lane_alone_has_the_bits_it_has_in_a_block(n: int, k: int, d: int, intercept) -> None:
    """A run's numbers must not depend on the block it ran in (jobs, resume, block
    size): one lane alone, even with one actor, where numpy would sum the only long
    axis pairwise, rounds as the same lane beside others."""
    R = 3
    rng = np.random.default_rng(n * 100 + k * 10 + d)
    block = HybridLanes(_wide(n, k, d), R, 0.7, intercept)
    alone = [HybridLanes(_wide(n, k, d), 1, 0.7, intercept) for _ in range(R)]
    for e in range(120):
        subtasks = rng.integers(2, size=R)
        z = rng.normal(size=(R, k))
        # wide magnitudes and exact zeros: a different order of sums would show
        contexts = rng.normal(size=(R, n, d)) * 10.0 ** rng.integers(-3, 4, size=(R, n, d))
        contexts[rng.random((R, n, d)) < 0.1] = 0.0
        actors, _ = block.select_lanes(subtasks, z, contexts, e, 0.0)
        rewards = rng.normal(size=R)
        for r, lane in enumerate(alone):
            one = slice(r, r + 1)
            got, _ = lane.select_lanes(subtasks[one], z[one], contexts[one], e, 0.0)
            assert got[0] == actors[r]
            assert lane.last_scores.tobytes() == block.last_scores[one].tobytes()
            lane.update_lanes(subtasks[one], z[one], contexts[one], actors[one], rewards[one])
        block.update_lanes(subtasks, z, contexts, actors, rewards)


@pytest.mark.parametrize(("k", "d"), [(2, 9), (9, 3)])
def test_sums_of_eight_or_more_features_match_literal_algorithm_2(k: int, d: int) -> None:
    n = 4
    policy = LinUCBHybrid(alpha=0.7)
    policy.bind(make_setting(n, k, d), np.random.default_rng(0))
    literal = LiteralHybrid(n, k, d, alpha=0.7)
    for request, rewards in random_stream(4, 300, n, k, d):
        decision = policy.select(request)
        expected = literal.scores(request.z, request.contexts)
        # rank-one updates vs explicit inverses: agree to rounding (rtol 1e-9)
        np.testing.assert_allclose(policy.last_scores, expected, rtol=1e-9, atol=1e-12)
        a = decision.actor
        policy.update(request, decision, rewards[a])
        literal.update(a, request.z, request.contexts[a], rewards[a])
