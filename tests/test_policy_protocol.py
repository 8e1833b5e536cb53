"""The selector protocol as an outside author meets it: the warm start cannot be
forgotten, ``scores`` explains a choice, and the ridge strength has one name."""

from __future__ import annotations

import numpy as np
import pytest

from policies import registry, scores_of
from policies.base import BaseSelector, Decision, Request, Setting
from policies.warmstart import LearningSelector, LoggedRows

SETTING = Setting(
    actor_names=("a", "b", "c"),
    actor_kinds=("crew", "crew", "ground"),
    subtask_names=("drill", "repair"),
    shared_features=("season",),
    actor_features=("f1", "f2"),
)


def logged(rewards: dict[str, list[float]]) -> LoggedRows:
    """Logged rows of subtask 'drill' with the given rewards per actor name."""
    actors = [name for name, values in rewards.items() for _ in values]
    values = [v for vs in rewards.values() for v in vs]
    n = len(values)
    return LoggedRows(
        subtask=["drill"] * n,
        actor=actors,
        observed_reward=values,
        shared=np.zeros((n, 1)),
        chosen_context=np.ones((n, 2)),
        probability=[1.0] * n,
        event=list(range(n)),
        hours=[0.0] * n,
    )


class MeanReward(LearningSelector):
    """Picks the actor with the highest mean reward so far (an author's first policy)."""

    def __init__(self, prior=None):
        self.prior = prior

    def bind(self, setting, rng):  # note: no self._warm_start() here
        super().bind(setting, rng)
        self.total = np.zeros(setting.n_actors)
        self.count = np.zeros(setting.n_actors)

    def select(self, request):
        return Decision(int(np.argmax(self.total / np.maximum(self.count, 1))), 1.0)

    def update(self, request, decision, reward):
        self.total[decision.actor] += reward
        self.count[decision.actor] += 1


class EarlyCaller(MeanReward):
    """Calls _warm_start before its own state exists, as old instructions allowed."""

    def bind(self, setting, rng):
        self._warm_start()
        super().bind(setting, rng)
        self.extra = 0

    def update(self, request, decision, reward):
        super().update(request, decision, reward)
        self.extra += 1


def bound(selector, rows: LoggedRows):
    selector.hand_prior([rows])
    selector.bind(SETTING, np.random.default_rng(0))
    return selector


def test_a_bind_without_warm_start_is_primed_anyway() -> None:
    rows = logged({"a": [1.0, 3.0], "c": [5.0]})
    policy = bound(MeanReward(prior="prior.csv"), rows)
    assert policy.total.tolist() == [4.0, 0.0, 5.0]
    assert policy.count.tolist() == [2.0, 0.0, 1.0]


def test_an_explicit_or_nested_warm_start_replays_once_after_the_state_exists() -> None:
    rows = logged({"b": [2.0, 2.0, 2.0]})
    policy = bound(EarlyCaller(prior="prior.csv"), rows)
    # three rows, replayed once, after EarlyCaller.bind made `extra` (else AttributeError)
    assert policy.extra == 3
    assert policy.count.tolist() == [0.0, 3.0, 0.0]
    # rebinding resets and primes again, still once
    policy.bind(SETTING, np.random.default_rng(1))
    assert policy.extra == 3


def test_a_built_in_learner_subclass_is_primed_once() -> None:
    base = registry.get("linucb_disjoint")

    class Mine(base):
        def bind(self, setting, rng):
            super().bind(setting, rng)
            self.updates = 0

        def update(self, request, decision, reward):
            super().update(request, decision, reward)
            self.updates += 1

    policy = bound(Mine(prior="p.csv"), logged({"a": [1.0], "b": [0.5, 0.25]}))
    assert policy.updates == 3


def request(contexts: np.ndarray, available=None) -> Request:
    n = len(contexts)
    mask = np.ones(n, dtype=bool) if available is None else np.asarray(available)
    return Request(0, np.array([0.5]), contexts, mask)


CONTEXTS = np.array([[1.0, 0.0], [3.0, 4.0], [0.0, 2.0]])


def test_linucb_disjoint_scores_are_the_untrained_bound_with_its_ridge() -> None:
    # no data: theta = 0 and A = lambda_ I, so score_a = alpha * |x_a| / sqrt(lambda_)
    policy = registry.make("linucb_disjoint", {"alpha": 2.0, "lambda_": 4.0})
    policy.bind(SETTING, np.random.default_rng(0))
    req = request(CONTEXTS)
    decision = policy.select(req)
    expected = 2.0 * np.linalg.norm(CONTEXTS, axis=1) / 2.0  # [1, 5, 2]
    np.testing.assert_allclose(scores_of(policy, req), expected, rtol=1e-12)
    assert decision.actor == 1


def test_lints_ridge_scales_its_sampling_width() -> None:
    # no data: score_a = v * |x_a| / sqrt(lambda_) * N(0, 1), the same normal draws
    # for every lambda_ (same stream), so the scores scale by 1 / sqrt(lambda_)
    out = {}
    for lam in (1.0, 9.0):
        policy = registry.make("lints", {"lambda_": lam})
        policy.bind(SETTING, np.random.default_rng(7))
        req = request(CONTEXTS)
        policy.select(req)
        out[lam] = scores_of(policy, req)
    np.testing.assert_allclose(out[9.0], out[1.0] / 3.0, rtol=1e-12)


def test_every_built_in_has_scores_or_says_it_has_none() -> None:
    knowledge = {
        "success_failure_ratio": np.array([[1.0, 2.0], [3.0, 0.5], [2.0, 1.0]]),
        "informed_table": np.array([[0, 1, 5], [2, 0, 0]]),
    }
    setting = Setting(
        **{**{f: getattr(SETTING, f) for f in SETTING.__slots__}, "knowledge": knowledge}
    )
    req = request(CONTEXTS, available=[True, False, True])
    # the built-ins only: other tests register policies of their own in this process
    builtins = [n for n in registry.names() if registry.get(n).__module__.startswith("policies.")]
    assert len(builtins) >= 10
    for name in builtins:
        policy = registry.make(name)
        policy.bind(setting, np.random.default_rng(3))
        decision = policy.select(req)
        scores = scores_of(policy, req)
        if name == "random":
            assert scores is None
            continue
        assert scores is not None and scores.shape == (3,), name
        if decision.probability < 1.0:
            continue  # a sampled choice (epsilon_greedy, lints, softmax) need not be the best
        # a deterministic choice is the best score among the available actors
        masked = np.where(req.available, scores, -np.inf)
        assert masked[decision.actor] == masked.max(), name


def test_static_table_scores_rank_its_table() -> None:
    setting = Setting(
        **{**{f: getattr(SETTING, f) for f in SETTING.__slots__},
           "knowledge": {"informed_table": np.array([[0, 1, 5], [2, 0, 0]])}}
    )  # fmt: skip
    policy = registry.make("informed_static")
    policy.bind(setting, np.random.default_rng(0))
    req = request(CONTEXTS)
    policy.select(req)
    assert scores_of(policy, req).tolist() == [0.0, 1.0, 2.0]


def test_a_selector_without_scores() -> None:
    class Plain:
        def select(self, request):
            return Decision(0)

    assert scores_of(Plain(), request(CONTEXTS)) is None
    assert BaseSelector().scores(request(CONTEXTS)) is None


@pytest.mark.parametrize(
    "name", ["linucb_disjoint", "lints", "epsilon_greedy", "linucb_discounted"]
)
def test_the_ridge_has_one_name_and_its_bound(name: str) -> None:
    cls = registry.get(name)
    declared = registry.declared_parameters(cls)
    assert declared["lambda_"].default == 1.0
    assert registry.check_parameters(cls, {"lambda_": 0.5}) == []
    [(key, why)] = registry.check_parameters(cls, {"lambda_": 0.0})
    assert key == ("lambda_",) and "expected a number > 0" in why
