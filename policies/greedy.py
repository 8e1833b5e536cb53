"""Epsilon-greedy over per-actor ridge regressions."""

from __future__ import annotations

import numpy as np

from policies.base import Setting
from policies.lanes import OneLane
from policies.linucb import RidgeLanes, masked_argmax
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept


@register("epsilon_greedy")
class EpsilonGreedy(OneLane, LearningSelector):
    """Epsilon-greedy: the best predicted actor, or with probability epsilon a uniform one.

    Per subtask type and actor a, a ridge regression ``theta_a = (lambda_ I + sum x x^T)^-1
    sum r x`` on the features ``x = request.contexts[a]`` (plus a constant 1 if
    ``intercept``) predicts the reward ``x . theta_a``. With probability
    ``1 - epsilon`` the best predicted available actor is chosen (ties: lowest
    index), otherwise one drawn uniformly among the available actors (from
    ``self.rng``). ``Decision.probability`` is ``1 - epsilon + epsilon / n_available``
    for the greedy actor and ``epsilon / n_available`` for any other. Runs in lanes.

    Parameters:
        epsilon: exploration probability, in [0, 1], default 0.1.
        lambda_: ridge regularisation, default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self,
        epsilon: float = 0.1,
        lambda_: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
    ):
        self.epsilon = epsilon
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> GreedyLanes:
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
        return GreedyLanes(settings[0], rngs, self.epsilon, float(self.lambda_), self.intercept)


class GreedyLanes:
    def __init__(self, setting, rngs, epsilon: float, lam: float, intercept: bool):
        d = len(setting.actor_features) + bool(intercept)
        R = len(rngs)
        self.model = RidgeLanes(R, setting.n_subtasks, setting.n_actors, d, lam)
        self.rngs, self.epsilon, self.intercept = rngs, epsilon, intercept
        self.last_scores = np.zeros((R, setting.n_actors))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        X = with_intercept(contexts, self.intercept)
        self.last_scores = self.model.mean(subtasks, X)
        greedy = masked_argmax(self.last_scores, available)
        R, n = self.last_scores.shape
        actors = greedy.copy()
        probabilities = np.empty(R)
        eps = self.epsilon
        for r, rng in enumerate(self.rngs):  # each lane's own stream, as a scalar selector
            choices = np.arange(n) if available is None else np.flatnonzero(available[r])
            share = eps / len(choices)
            if rng.random() < eps:
                actors[r] = choices[rng.integers(len(choices))]
            probabilities[r] = 1.0 - eps + share if actors[r] == greedy[r] else share
        return actors, probabilities

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        x = with_intercept(contexts[self.model.rr, actors], self.intercept)
        self.model.update(subtasks, actors, x, rewards)
