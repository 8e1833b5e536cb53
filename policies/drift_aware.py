"""Drift-aware selectors: a sliding window and a change detector, one bandit per subtask type.

``sliding_linucb`` is SW-LinUCB (Cheung, Simchi-Levi and Zhu, "Learning to optimize
under non-stationarity", AISTATS 2019): LinUCB whose ridge models see only the last
``window`` observations of their subtask type's bandit, so what the humans were like
before a change leaves the estimate after ``window`` decisions at most, where
``linucb_discounted`` (Russac et al. 2019) fades it geometrically.

``m_ucb`` is M-UCB (Cao, Wen, Kveton and Xie, "Nearly optimal adaptive procedure with
change detection for piecewise-stationary bandit", AISTATS 2019): UCB1 with forced
round-robin exploration and a two-half-window mean-shift test on every arm; a detected
change restarts the subtask type's bandit.

Both are ordinary (scalar) selectors: the engines run R of them side by side
(``policies.lanes.ScalarLanes``). Both are deterministic and take their rewards in any
order and as late as the world tells them (``assistance.feedback: on_completion``):
a window holds the observations in the order they were told.
"""

from __future__ import annotations

import numpy as np

from policies.base import Decision, Request, Setting, choose_among
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept


@register("sliding_linucb")
class SlidingLinUCB(LearningSelector):
    """Sliding-window LinUCB (Cheung, Simchi-Levi and Zhu 2019), one window per subtask type.

    Per subtask type j, the last ``window`` observations ``(a_s, x_s, r_s)`` told to that
    type's bandit (older ones are forgotten); per actor a,
    ``A_a = lambda_ I + sum_(s in window, a_s = a) x_s x_s^T``, ``b_a = sum r_s x_s``,
    ``theta_a = A_a^-1 b_a``; score ``x . theta_a + alpha sqrt(x^T A_a^-1 x)`` with
    ``x = request.contexts[a]`` (plus a constant 1 if ``intercept``), the best available
    actor taken (ties: lowest index). A model is recomputed from its window's rows
    whenever an observation enters or leaves it (no rank-one downdates to drift).
    ``alpha`` stands in for the paper's radius ``beta``, as LinUCB's does.

    Parameters:
        window: observations per subtask type's bandit kept, default 200.
        alpha: width of the confidence bound (exploration), default 1.0.
        lambda_: ridge regularisation, default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    deterministic = True

    def __init__(
        self,
        window: int = 200,
        alpha: float = 1.0,
        lambda_: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
    ):
        self.window = window
        self.alpha = alpha
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        S, n = setting.n_subtasks, setting.n_actors
        d = len(setting.actor_features) + bool(self.intercept)
        self.Ainv = np.broadcast_to(np.eye(d) / self.lambda_, (S, n, d, d)).copy()
        self.theta = np.zeros((S, n, d))
        # a ring of the last `window` observations per type: slot = count % window
        self.ring_actor = np.full((S, self.window), -1, dtype=np.int64)
        self.ring_x = np.zeros((S, self.window, d))
        self.ring_r = np.zeros((S, self.window))
        self.told = np.zeros(S, dtype=np.int64)
        self.last_scores = np.zeros(n)

    def select(self, request: Request) -> Decision:
        j = request.subtask
        X = with_intercept(request.contexts, self.intercept)
        mean = (X * self.theta[j]).sum(axis=-1)
        var = ((X[:, :, None] * self.Ainv[j]).sum(axis=-2) * X).sum(axis=-1)
        self.last_scores = mean + self.alpha * np.sqrt(np.maximum(var, 0.0))
        return Decision(choose_among(self.last_scores, np.asarray(request.available)), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        j, a = request.subtask, decision.actor
        slot = self.told[j] % self.window
        gone = int(self.ring_actor[j, slot])
        self.ring_actor[j, slot] = a
        self.ring_x[j, slot] = with_intercept(np.asarray(request.contexts)[a], self.intercept)
        self.ring_r[j, slot] = reward
        self.told[j] += 1
        for actor in {a, gone} - {-1}:
            self._refit(j, actor)

    def _refit(self, j: int, a: int) -> None:
        rows = self.ring_actor[j] == a
        X, r = self.ring_x[j, rows], self.ring_r[j, rows]
        A = self.lambda_ * np.eye(X.shape[1]) + X.T @ X
        self.Ainv[j, a] = np.linalg.inv(A)
        self.theta[j, a] = self.Ainv[j, a] @ (X.T @ r)

    def scores(self, request: Request) -> np.ndarray:
        """The UCB index of every actor at the last ``select``."""
        return self.last_scores.copy()


@register("m_ucb")
class MUCB(LearningSelector):
    """M-UCB (Cao, Wen, Kveton and Xie 2019): UCB1 that restarts on a detected change.

    Non-contextual, one bandit per subtask type with K = n actors; rewards are clipped to
    ``[0, reward_max]`` and divided by it. With ``t`` the bandit's decisions since its
    last restart and ``m = floor(K / gamma)``, decision t plays actor ``t mod m`` when
    that is < K and the actor is available (forced exploration, a share ``gamma``);
    otherwise an available actor never tried since the restart (lowest index), else
    ``argmax mean_a + sqrt(2 log(t) / N_a)``. Every reward told enters its actor's
    window of the last ``window`` rewards since the restart; once full, a change is
    declared when ``|sum of its newer half - sum of its older half| > threshold``, and
    the bandit restarts (counts, means and windows of every actor cleared, t = 0).
    ``window`` must be even. Deterministic.

    Parameters:
        window: rewards per actor in the change test (even), default 50.
        threshold: the test's bound on the halves' difference of sums, in units of
            ``reward_max``, default 5.0.
        gamma: share of forced exploration, in [0, 1), default 0.05.
        reward_max: upper end of the reward range; larger rewards are clipped, default 2.5.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    deterministic = True

    def __init__(
        self,
        window: int = 50,
        threshold: float = 5.0,
        gamma: float = 0.05,
        reward_max: float = 2.5,
        prior: PriorSpec = None,
    ):
        if window % 2:
            raise ValueError(f"window must be even, got {window}")
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma must be in [0, 1), got {gamma}")
        self.window = window
        self.threshold = threshold
        self.gamma = gamma
        self.reward_max = reward_max
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        S, n = setting.n_subtasks, setting.n_actors
        self.t = np.zeros(S, dtype=np.int64)
        self.pulls = np.zeros((S, n), dtype=np.int64)
        self.sums = np.zeros((S, n))
        self.recent = np.zeros((S, n, self.window))  # each actor's last rewards, a ring
        self.restarts = np.zeros(S, dtype=np.int64)
        self.last_scores = np.zeros(n)

    def select(self, request: Request) -> Decision:
        j, available = request.subtask, np.asarray(request.available)
        K, t = self.setting.n_actors, int(self.t[j])
        self.t[j] += 1
        period = int(K // self.gamma) if self.gamma > 0 else 0
        N = self.pulls[j]
        with np.errstate(divide="ignore", invalid="ignore"):
            bonus = np.sqrt(2.0 * np.log(max(t, 1)) / N)
            scores = np.where(N > 0, self.sums[j] / np.maximum(N, 1) + bonus, np.inf)
        forced = t % period if period else K
        if forced < K and available[forced]:
            scores = np.where(np.arange(K) == forced, np.inf, np.minimum(scores, 1e300))
        self.last_scores = scores
        return Decision(choose_among(scores, available), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        j, a = request.subtask, decision.actor
        y = min(max(float(reward), 0.0), self.reward_max) / self.reward_max
        self.recent[j, a, self.pulls[j, a] % self.window] = y
        self.pulls[j, a] += 1
        self.sums[j, a] += y
        if self.pulls[j, a] >= self.window:
            w, half = self.window, self.window // 2
            last = self.pulls[j, a]
            # the ring's slots in the order told: oldest first
            order = (np.arange(last - w, last)) % w
            values = self.recent[j, a, order]
            if abs(values[half:].sum() - values[:half].sum()) > self.threshold:
                self.t[j] = 0
                self.pulls[j] = 0
                self.sums[j] = 0.0
                self.recent[j] = 0.0
                self.restarts[j] += 1

    def scores(self, request: Request) -> np.ndarray:
        """The index of every actor at the last ``select`` (+inf: untried or forced)."""
        return self.last_scores.copy()
