"""Linear Thompson sampling (Agrawal and Goyal 2013), one ridge model per actor."""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from policies.base import Setting
from policies.lanes import OneLane
from policies.linucb import RidgeLanes, _masked_argmax
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept

# Gauss-Hermite rule for E[g(Y)], Y ~ N(m, s^2): the choice probability integral
_GH_NODES, _GH_WEIGHTS = np.polynomial.hermite.hermgauss(64)
_GH_NODES = np.sqrt(2.0) * _GH_NODES
_GH_WEIGHTS = _GH_WEIGHTS / np.sqrt(np.pi)


def argmax_probability(
    mean: np.ndarray, sd: np.ndarray, actor: int, available: np.ndarray
) -> float:
    """P(actor has the largest score) for independent scores ``N(mean_a, sd_a^2)``.

    Only available actors compete; ties between deterministic scores (``sd = 0``)
    go to the lower index, as in :func:`policies.base.choose_among`. The integral
    ``int phi_actor(y) prod_b Phi((y - mean_b) / sd_b) dy`` is evaluated by a
    64-node Gauss-Hermite rule (accurate to ~1e-3 or better unless the scores'
    spreads differ by orders of magnitude). The result is clipped to
    ``[tiny, 1]`` so that a logged probability is always positive.
    """
    others = np.flatnonzero(available)
    others = others[others != actor]
    if sd[actor] > 0:
        y = mean[actor] + sd[actor] * _GH_NODES
        w = _GH_WEIGHTS
    else:
        y = np.array([mean[actor]])
        w = np.ones(1)
    m, s = mean[others], sd[others]
    random = s > 0
    terms = np.empty((len(y), len(others)))
    terms[:, random] = ndtr((y[:, None] - m[random]) / s[random])
    fixed = ~random
    later = others[fixed] > actor
    terms[:, fixed] = (y[:, None] > m[fixed]) | ((y[:, None] == m[fixed]) & later)
    p = float(w @ np.prod(terms, axis=1))
    return min(max(p, np.finfo(float).tiny), 1.0)


@register("lints")
class LinearThompson(OneLane, LearningSelector):
    """Linear Thompson sampling (Agrawal and Goyal 2013) with one ridge model per actor.

    Model, per subtask type and actor a: ``r = x . theta_a + noise`` with features
    ``x = request.contexts[a]`` (plus a constant 1 if ``intercept``). With
    ``B_a = I + sum x x^T`` and ``f_a = sum r x``, the sampling distribution is
    ``theta_a ~ N(B_a^-1 f_a, v^2 B_a^-1)`` as in Agrawal and Goyal (it is the
    Bayesian posterior under the prior ``theta_a ~ N(0, v^2 I)`` and Gaussian
    noise of variance ``v^2``). Each request draws one score per actor; since the
    score ``x_a . theta_a`` of independent per-actor posteriors is itself
    ``N(x_a . theta_hat_a, v^2 x_a^T B_a^-1 x_a)``, the score is sampled directly
    (one normal per actor from ``self.rng``), which has exactly the law of
    sampling theta_a first. The best available score wins.

    ``Decision.probability`` is the probability that this actor's score is the
    largest among the available actors, computed by deterministic numerical
    integration (Gauss-Hermite, see :func:`argmax_probability`), not by extra
    Monte Carlo draws: it uses no random numbers.

    Parameters:
        v: posterior scale (the v of Agrawal and Goyal; larger explores more), default 0.5.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(self, v: float = 0.5, intercept: bool = False, prior: PriorSpec = None):
        self.v = v
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> ThompsonLanes:
        return ThompsonLanes(settings[0], rngs, self.v, self.intercept)


class ThompsonLanes:
    def __init__(
        self, setting: Setting, rngs: list[np.random.Generator], v: float, intercept: bool
    ):
        d = len(setting.actor_features) + bool(intercept)
        R = len(rngs)
        self.model = RidgeLanes(R, setting.n_subtasks, setting.n_actors, d, 1.0)
        self.rngs, self.v, self.intercept = rngs, v, intercept
        self.last_scores = np.zeros((R, setting.n_actors))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        X = with_intercept(contexts, self.intercept)
        mean, var = self.model.mean_and_variance(subtasks, X)
        sd = self.v * np.sqrt(var)
        R, n = mean.shape
        noise = np.stack([rng.standard_normal(n) for rng in self.rngs])
        self.last_scores = mean + sd * noise
        actors = _masked_argmax(self.last_scores, available)
        mask = np.ones((R, n), dtype=bool) if available is None else available
        probabilities = np.array(
            [argmax_probability(mean[r], sd[r], int(actors[r]), mask[r]) for r in range(R)]
        )
        return actors, probabilities

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        x = with_intercept(contexts[self.model.rr, actors], self.intercept)
        self.model.update(subtasks, actors, x, rewards)
