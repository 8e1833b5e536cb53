"""Epsilon-greedy over per-actor ridge regressions."""

from __future__ import annotations

import numpy as np

from policies.base import Decision, Request, Setting, choose_among
from policies.linucb import RidgeArms
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept


@register("epsilon_greedy")
class EpsilonGreedy(LearningSelector):
    """Epsilon-greedy: the best predicted actor, or with probability epsilon a uniform one.

    Per subtask type and actor a, a ridge regression ``theta_a = (lambda_ I + sum x x^T)^-1
    sum r x`` on the features ``x = request.contexts[a]`` (plus a constant 1 if
    ``intercept``) predicts the reward ``x . theta_a``. With probability
    ``1 - epsilon`` the best predicted available actor is chosen (ties: lowest
    index), otherwise one drawn uniformly among the available actors (from
    ``self.rng``). ``Decision.probability`` is ``1 - epsilon + epsilon / n_available``
    for the greedy actor and ``epsilon / n_available`` for any other.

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

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        if not 0.0 <= self.epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {self.epsilon}")
        d = len(setting.actor_features) + bool(self.intercept)
        self.model = RidgeArms(setting.n_subtasks, setting.n_actors, d, float(self.lambda_))
        self.last_scores = np.zeros(setting.n_actors)
        self._warm_start()

    def select(self, request: Request) -> Decision:
        X = with_intercept(request.contexts, self.intercept)
        j = request.subtask
        self.last_scores = np.einsum("nd,nd->n", X, self.model.theta[j])
        available = np.asarray(request.available, dtype=bool)
        greedy = choose_among(self.last_scores, available)
        n_available = int(available.sum())
        share = self.epsilon / n_available
        if self.rng.random() < self.epsilon:
            actor = int(np.flatnonzero(available)[self.rng.integers(n_available)])
        else:
            actor = greedy
        probability = 1.0 - self.epsilon + share if actor == greedy else share
        return Decision(actor, probability)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        x = with_intercept(request.contexts[decision.actor], self.intercept)
        self.model.update(request.subtask, decision.actor, x, float(reward))
