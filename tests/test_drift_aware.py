"""sliding_linucb forgets what slid out of its window, and m_ucb restarts on a change it
detects (and not without one)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario

from mission.config import ScenarioError
from policies import registry
from policies.base import Decision, Request, Setting

SETTING = Setting(
    actor_names=("a", "b"),
    actor_kinds=("crew", "ground"),
    subtask_names=("drill", "repair"),
    shared_features=(),
    actor_features=("f1",),
)
ONES = np.ones((2, 1))


def request(t: int, subtask: int = 0) -> Request:
    return Request(subtask, np.zeros(0), ONES, np.ones(2, dtype=bool), event=t)


def bound(name: str, **params):
    policy = registry.make(name, params)
    policy.bind(SETTING, np.random.default_rng(0))
    return policy


def test_the_window_model_is_the_ridge_fit_of_its_last_observations() -> None:
    policy = bound("sliding_linucb", window=3, lambda_=2.0)
    rewards = [1.0, 5.0, 2.0, 7.0, 4.0]
    for t, r in enumerate(rewards):
        policy.update(request(t), Decision(0), r)
    policy.update(request(9, subtask=1), Decision(1), 100.0)  # another type's window
    # x = 1: theta = sum r / (lambda_ + count) over the window's last three
    assert policy.theta[0, 0, 0] == pytest.approx(sum(rewards[-3:]) / (2.0 + 3))
    assert policy.Ainv[0, 0, 0, 0] == pytest.approx(1 / 5)
    assert policy.theta[0, 1, 0] == 0.0 and policy.theta[1, 1, 0] == pytest.approx(100 / 3)


def test_an_actor_whose_rows_all_slid_out_is_back_at_its_prior() -> None:
    policy = bound("sliding_linucb", window=2)
    policy.update(request(0), Decision(1), 3.0)
    for t in range(1, 3):
        policy.update(request(t), Decision(0), 1.0)
    assert policy.theta[0, 1, 0] == 0.0 and policy.Ainv[0, 1, 0, 0] == 1.0


def test_after_a_change_the_window_turns_to_the_new_best_and_the_full_memory_lags() -> None:
    """Actor a pays 1 then 0 after t = 300; b pays 0.5 throughout."""

    def after_change(policy) -> int:
        picks = 0
        for t in range(600):
            decision = policy.select(request(t))
            reward = (1.0 if t < 300 else 0.0) if decision.actor == 0 else 0.5
            policy.update(request(t), decision, reward)
            picks += t >= 300 and decision.actor == 1
        return picks

    sliding = after_change(bound("sliding_linucb", window=50, alpha=0.1))
    stationary = after_change(bound("linucb_disjoint", alpha=0.1))
    assert sliding > 200 and sliding > stationary + 50


def feed(policy, means, steps: int, start: int = 0, seed: int = 0) -> None:
    rng = np.random.default_rng(seed)
    for t in range(start, start + steps):
        decision = policy.select(request(t))
        reward = float(np.clip(means[decision.actor] + rng.normal(0, 0.1), 0, 2.5))
        policy.update(request(t), decision, reward)


def test_m_ucb_restarts_on_a_change_and_not_without_one() -> None:
    policy = bound("m_ucb", window=20, threshold=3.0, gamma=0.1)
    feed(policy, [2.0, 1.0], 400)
    assert policy.restarts[0] == 0  # noise alone (sd 0.1 of 2.5) stays under the test
    feed(policy, [0.2, 1.0], 100, start=400)
    assert policy.restarts[0] >= 1
    # after the restart the bandit is back to exploring: both actors tried again
    assert (policy.pulls[0] > 0).all()
    assert policy.restarts[1] == 0


def test_m_ucb_forces_its_round_robin() -> None:
    policy = bound("m_ucb", gamma=0.5)  # period floor(2 / 0.5) = 4: t = 0, 1 forced
    chosen = []
    for t in range(8):
        decision = policy.select(request(t))
        chosen.append(decision.actor)
        policy.update(request(t), decision, 2.0 if decision.actor == 1 else 0.0)
    assert chosen[0:2] == [0, 1] and chosen[4:6] == [0, 1]
    assert chosen[2:4] == [1, 1] and chosen[6:8] == [1, 1]


@pytest.mark.parametrize(
    ("params", "why"),
    [({"window": 7}, "window must be even"), ({"gamma": 1.0}, r"gamma must be in \[0, 1\)")],
)
def test_m_ucb_refuses_an_odd_window_or_no_ucb(params: dict, why: str) -> None:
    with pytest.raises(ScenarioError, match=why):
        small_scenario(policies=[{"name": "m_ucb", **params}])
