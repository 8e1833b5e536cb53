"""KL-empirical UCB (Cappé, Garivier, Maillard, Munos, Stoltz 2013), non-contextual.

The index of an arm with empirical distribution ``p`` on a finite support ``v``
(increasing, largest value ``M``) is

    U = max { sum_i q_i v_i : q a distribution on v, KL(p || q) <= eps }.

Its one-dimensional dual (Filippi, Cappé, Garivier, Allerton 2010, section 3.2) is

    U = min over mu >= M of  h(mu) = mu - exp( sum_i p_i log(mu - v_i) - eps ).

Derivation used here: for mu > M the Lagrangian stationarity gives
``q_i(mu) = p_i / ((mu - v_i) B(mu))`` with ``B(mu) = sum_i p_i / (mu - v_i)``, whose
divergence is ``f(mu) = KL(p || q(mu)) = sum_i p_i log(mu - v_i) + log B(mu)``.
``f`` is decreasing and convex on (M, inf) (``f' = B - C/B <= 0`` with
``C = sum p/(mu-v)^2``; ``f'' >= 0`` by Cauchy-Schwarz), tends to 0 at infinity, and
to +inf at M when ``p(M) > 0``. Hence:

* if ``p(M) = 0`` and ``f(M) <= eps`` (boundary case), the optimum puts the spare
  mass on ``M``: ``q_i = lambda p_i / (M - v_i)`` with
  ``log lambda = sum p_i log(M - v_i) - eps``, and ``U = M - lambda = h(M)``;
* otherwise ``U = sum_i q_i(mu*) v_i`` at the unique root ``f(mu*) = eps`` in
  (M, inf), found by a safeguarded Newton iteration that always keeps a bracket
  ``[lo, hi]`` of the root (bisection whenever a Newton step leaves it).
"""

from __future__ import annotations

import math

import numpy as np

from policies.base import Decision, Request, Setting
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec


def kl_upper_bounds(
    P: np.ndarray,
    v: np.ndarray,
    eps: np.ndarray,
    mu_start: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_iter: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """KL upper confidence bounds of several distributions on one support.

    Args:
        P: distributions, shape ``(n, K)`` (rows sum to 1), on the support ``v``.
        v: support values, shape ``(K,)``, strictly increasing; ``v[-1]`` is the
            upper bound ``M`` of the rewards (its mass may be zero).
        eps: KL radii, shape ``(n,)``; ``eps <= 0`` gives the empirical mean.
        mu_start: optional starting points of the dual variable (a previous
            solution, from the second return value); ``nan`` entries are ignored.
        rtol: the iteration stops once a Newton step moves ``mu - M`` by less than
            this fraction (the error left is then of the order of its square).
        max_iter: cap on iterations (the bracket guarantees progress regardless).

    Returns:
        ``(U, mu)``: the bounds and the dual solutions ``mu*`` (``nan`` where the
        bound is closed-form: boundary case, zero radius or all mass on ``M``).
    """
    P = np.atleast_2d(np.asarray(P, dtype=float))
    v = np.asarray(v, dtype=float)
    eps = np.broadcast_to(np.asarray(eps, dtype=float), P.shape[:1])
    n = P.shape[0]
    M = v[-1]
    gap = M - v  # >= 0, zero only in the last column
    mean = P @ v
    U = mean.copy()
    mu = np.full(n, np.nan)

    pM = P[:, -1]
    A_M = P[:, :-1] @ np.log(gap[:-1])
    B_M = P[:, :-1] @ (1.0 / gap[:-1])
    with np.errstate(divide="ignore"):
        f_M = np.where(pM > 0, np.inf, A_M + np.log(B_M))
    positive = eps > 0
    at_top = positive & (pM >= 1.0)
    U[at_top] = M
    boundary = positive & ~at_top & (f_M <= eps)
    U[boundary] = M - np.exp(A_M[boundary] - eps[boundary])
    interior = np.flatnonzero(positive & ~at_top & ~boundary)
    if interior.size == 0:
        return U, mu

    Pi, ei = P[interior], eps[interior]
    # start: the asymptotic root f(mu) ~ var / (2 (mu - mean)^2), or the caller's
    var = Pi @ (v * v) - mean[interior] ** 2
    s = mean[interior] + np.sqrt(np.maximum(var, 0.0) / (2.0 * ei)) - M
    s = np.maximum(s, 1e-3 * (M - v[0]))
    if mu_start is not None:
        start = np.asarray(mu_start, dtype=float)[interior] - M
        good = np.isfinite(start) & (start > 0)
        s = np.where(good, start, s)
    lo = np.zeros_like(s)  # f(M + lo) > eps: true at 0 for interior rows
    hi = np.full_like(s, np.inf)
    for _ in range(max_iter):
        Y = s[:, None] + gap[None, :]
        W = Pi / Y
        B = W.sum(axis=1)
        C = (W / Y).sum(axis=1)
        g = (Pi * np.log(Y)).sum(axis=1) + np.log(B) - ei
        hi = np.where(g < 0, np.minimum(hi, s), hi)
        lo = np.where(g > 0, np.maximum(lo, s), lo)
        fp = B - C / B  # < 0 unless p is a point mass, excluded above
        with np.errstate(divide="ignore", invalid="ignore"):
            new = s - g / fp
        bad = ~((new > lo) & (new < hi))
        if bad.any():
            finite_hi = np.isfinite(hi)
            geometric = np.sqrt(lo * np.where(finite_hi, hi, 1.0))
            bisect = np.where(lo > 0, np.where(hi > 4 * lo, geometric, 0.5 * (lo + hi)), 1e-3 * hi)
            new = np.where(bad, np.where(finite_hi, bisect, 4.0 * s), new)
        done = (np.abs(new - s) <= rtol * new) | (g == 0)
        s = new
        if done.all():
            break
    Y = s[:, None] + gap[None, :]
    W = Pi / Y
    # sum q_i v_i with q = W / sum W: no cancellation, unlike mu - 1/B
    U[interior] = (W @ v) / W.sum(axis=1)
    mu[interior] = M + s
    return U, mu


def kl_upper_bound(p: np.ndarray, v: np.ndarray, eps: float) -> float:
    """The KL upper confidence bound of one distribution ``p`` on support ``v``."""
    U, _ = kl_upper_bounds(np.asarray(p, dtype=float)[None, :], v, np.array([eps]))
    return float(U[0])


@register("klempucb")
class KLEmpUCB(LearningSelector):
    """KL-empirical UCB (Cappé et al. 2013), non-contextual, one bandit per subtask type.

    Rewards are clipped to ``[0, reward_max]`` and discretised into ``bins`` equal
    bins of width ``w = reward_max / bins``; a reward in bin i counts at the bin
    centre ``(i + 1/2) w`` (the top value ``reward_max`` falls in the last bin).
    The support of every empirical distribution is these ``bins`` centres plus the
    value ``reward_max`` itself, which therefore always has zero mass (the
    boundary case of the dual is where the spare mass goes). Index of actor a at
    decision t of a subtask bandit:
    ``U_a = max { E_q[v] : KL(p_a || q) <= c log(t) / N_a }``, with
    ``t = 1 +`` the number of rewards that bandit has been told (so t >= 2 as soon
    as any actor has a finite index, and log(t) > 0); an actor never tried has
    index +inf, and the lowest-index untried available actor is chosen. The
    context is ignored. The bound is solved by :func:`kl_upper_bounds`, warm-started
    from each actor's previous dual solution.

    Parameters:
        c: exploration scale multiplying log(t), default 5.0.
        reward_max: upper end of the reward range; larger rewards are clipped, default 2.5.
        bins: number of equal-width bins on ``[0, reward_max]``, default 50.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self, c: float = 5.0, reward_max: float = 2.5, bins: int = 50, prior: PriorSpec = None
    ):
        self.c = c
        self.reward_max = reward_max
        self.bins = bins
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        if self.reward_max <= 0 or self.bins < 1:
            raise ValueError("klempucb needs reward_max > 0 and bins >= 1")
        S, n = setting.n_subtasks, setting.n_actors
        width = self.reward_max / self.bins
        self.support = np.append((np.arange(self.bins) + 0.5) * width, float(self.reward_max))
        self.counts = np.zeros((S, n, self.bins + 1))
        self.pulls = np.zeros((S, n), dtype=np.int64)
        self.t = np.ones(S, dtype=np.int64)
        self.mu = np.full((S, n), np.nan)  # previous dual solutions, warm starts
        self.last_scores = np.full(n, np.inf)
        self._warm_start()

    def indices(self, subtask: int, actors: np.ndarray) -> np.ndarray:
        """The current index of each actor in ``actors`` (all tried) for ``subtask``."""
        N = self.pulls[subtask, actors].astype(float)
        P = self.counts[subtask, actors] / N[:, None]
        eps = self.c * math.log(self.t[subtask]) / N
        U, mu = kl_upper_bounds(P, self.support, eps, mu_start=self.mu[subtask, actors])
        self.mu[subtask, actors] = mu
        return U

    def select(self, request: Request) -> Decision:
        j = request.subtask
        available = np.asarray(request.available, dtype=bool)
        untried = available & (self.pulls[j] == 0)
        scores = np.full(len(available), -np.inf)
        if untried.any():
            scores[untried] = np.inf
            self.last_scores = scores
            return Decision(int(np.argmax(untried)), 1.0)
        actors = np.flatnonzero(available)
        scores[actors] = self.indices(j, actors)
        self.last_scores = scores
        # ties: lowest index (argmax returns the first maximum)
        return Decision(int(np.argmax(scores)), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        j, a = request.subtask, decision.actor
        r = min(max(float(reward), 0.0), float(self.reward_max))
        i = min(int(r * self.bins / self.reward_max), self.bins - 1)
        self.counts[j, a, i] += 1.0
        self.pulls[j, a] += 1
        self.t[j] += 1
