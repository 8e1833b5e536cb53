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

import numpy as np

from policies.base import Setting
from policies.lanes import OneLane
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
    # Sparse layout: only the (row, support point) pairs that carry mass, in row
    # then support order. Sums per row are np.bincount over that list, which adds
    # strictly in order: the result equals the dense sum (zero terms change no
    # bit) and each row is independent of the other rows and of their number, so
    # many runs can share one call (policies.lanes) and an empirical distribution
    # with few occupied bins costs little.
    # flatnonzero of a boolean mask is several times faster than nonzero of floats
    flat = np.flatnonzero(P.ravel() != 0.0)
    rows, cols = np.divmod(flat, P.shape[1])
    p = P.ravel()[flat]
    gap = M - v[cols]  # >= 0, zero only at the support point M

    def row_sum(values: np.ndarray, which: np.ndarray = rows, size: int = n) -> np.ndarray:
        return np.bincount(which, weights=values, minlength=size)

    mean = row_sum(p * v[cols])
    U = mean.copy()
    mu = np.full(n, np.nan)
    below = gap > 0
    pM = row_sum(np.where(below, 0.0, p))
    with np.errstate(divide="ignore"):
        safe_gap = np.where(below, gap, 1.0)
        A_M = row_sum(np.where(below, p * np.log(safe_gap), 0.0))
        B_M = row_sum(np.where(below, p / safe_gap, 0.0))
        f_M = np.where(pM > 0, np.inf, A_M + np.log(B_M))
    positive = eps > 0
    at_top = positive & (pM >= 1.0)
    U[at_top] = M
    boundary = positive & ~at_top & (f_M <= eps)
    U[boundary] = M - np.exp(A_M[boundary] - eps[boundary])
    is_interior = positive & ~at_top & ~boundary
    interior = np.flatnonzero(is_interior)
    if interior.size == 0:
        return U, mu

    m = interior.size
    position = np.cumsum(is_interior) - 1  # row -> index among interior rows
    keep = is_interior[rows]
    ri, pi, gi, vi = position[rows[keep]], p[keep], gap[keep], v[cols[keep]]
    ei = eps[interior]
    # start: the asymptotic root f(mu) ~ var / (2 (mu - mean)^2), or the caller's
    var = row_sum(pi * (vi * vi), ri, m) - mean[interior] ** 2
    s = mean[interior] + np.sqrt(np.maximum(var, 0.0) / (2.0 * ei)) - M
    s = np.maximum(s, 1e-3 * (M - v[0]))
    if mu_start is not None:
        start = np.asarray(mu_start, dtype=float)[interior] - M
        good = np.isfinite(start) & (start > 0)
        s = np.where(good, start, s)
    lo = np.zeros_like(s)  # f(M + lo) > eps: true at 0 for interior rows
    hi = np.full_like(s, np.inf)
    active = np.ones(m, dtype=bool)
    for _ in range(max_iter):
        Y = s[ri] + gi
        W = pi / Y
        B = row_sum(W, ri, m)
        C = row_sum(W / Y, ri, m)
        g = row_sum(pi * np.log(Y), ri, m) + np.log(B) - ei
        hi = np.where(active & (g < 0), np.minimum(hi, s), hi)
        lo = np.where(active & (g > 0), np.maximum(lo, s), lo)
        fp = B - C / B  # < 0 unless p is a point mass, excluded above
        with np.errstate(divide="ignore", invalid="ignore"):
            new = s - g / fp
        bad = ~((new > lo) & (new < hi))
        if bad.any():
            finite_hi = np.isfinite(hi)
            with np.errstate(invalid="ignore"):
                geometric = np.sqrt(lo * np.where(finite_hi, hi, 1.0))
            bisect = np.where(lo > 0, np.where(hi > 4 * lo, geometric, 0.5 * (lo + hi)), 1e-3 * hi)
            new = np.where(bad, np.where(finite_hi, bisect, 4.0 * s), new)
        done = (np.abs(new - s) <= rtol * new) | (g == 0)
        s = np.where(active, new, s)
        active &= ~done
        if not active.any():
            break
    W = pi / (s[ri] + gi)
    # sum q_i v_i with q = W / sum W: no cancellation, unlike mu - 1/B
    U[interior] = row_sum(W * vi, ri, m) / row_sum(W, ri, m)
    mu[interior] = M + s
    return U, mu


def kl_upper_bound(p: np.ndarray, v: np.ndarray, eps: float) -> float:
    """The KL upper confidence bound of one distribution ``p`` on support ``v``."""
    U, _ = kl_upper_bounds(np.asarray(p, dtype=float)[None, :], v, np.array([eps]))
    return float(U[0])


@register("klempucb")
class KLEmpUCB(OneLane, LearningSelector):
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
    from each actor's previous dual solution. Runs in lanes (:mod:`policies.lanes`):
    the scalar selector is one lane.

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

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> KLLanes:
        if self.reward_max <= 0 or self.bins < 1:
            raise ValueError("klempucb needs reward_max > 0 and bins >= 1")
        return KLLanes(settings[0], len(settings), self.c, self.reward_max, self.bins)

    # the single lane's state, for inspection
    support = property(lambda self: self.lane.support)
    counts = property(lambda self: self.lane.counts[0])
    pulls = property(lambda self: self.lane.pulls[0])
    t = property(lambda self: self.lane.t[0])
    mu = property(lambda self: self.lane.mu[0])


class KLLanes:
    """R lanes of KL-empirical UCB; state arrays carry a leading lane axis."""

    def __init__(self, setting: Setting, R: int, c: float, reward_max: float, bins: int):
        S, n = setting.n_subtasks, setting.n_actors
        self.c, self.reward_max, self.bins = c, float(reward_max), bins
        width = self.reward_max / bins
        self.support = np.append((np.arange(bins) + 0.5) * width, self.reward_max)
        self.counts = np.zeros((R, S, n, bins + 1))
        self.pulls = np.zeros((R, S, n), dtype=np.int64)
        self.t = np.ones((R, S), dtype=np.int64)
        self.mu = np.full((R, S, n), np.nan)  # previous dual solutions, warm starts
        self.last_scores = np.full((R, n), np.inf)
        self.rr = np.arange(R)

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        rr, j = self.rr, subtasks
        pulls = self.pulls[rr, j]  # (R, n)
        if available is None:
            available = np.ones(pulls.shape, dtype=bool)
        untried = available & (pulls == 0)
        exploring = untried.any(axis=1)
        scores = np.where(untried, np.inf, -np.inf)
        actors = untried.argmax(axis=1)  # lowest-index untried available actor
        known = np.flatnonzero(~exploring)
        if known.size:
            jk = j[known]
            N = pulls[known].astype(float)  # (m, n), all >= 1 where available
            N_safe = np.maximum(N, 1.0)
            P = self.counts[known, jk] / N_safe[..., None]
            eps = self.c * np.log(self.t[known, jk])[:, None] / N_safe
            n_actors = N.shape[1]
            U, mu = kl_upper_bounds(
                P.reshape(-1, P.shape[-1]),
                self.support,
                eps.reshape(-1),
                mu_start=self.mu[known, jk].reshape(-1),
            )
            U = U.reshape(-1, n_actors)
            tried = N > 0
            self.mu[known, jk] = np.where(tried, mu.reshape(-1, n_actors), self.mu[known, jk])
            U = np.where(available[known], U, -np.inf)
            scores[known] = U
            # ties: lowest index (argmax returns the first maximum)
            actors[known] = U.argmax(axis=1)
        self.last_scores = scores
        return actors, np.ones(len(actors))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        rr, j, a = self.rr, subtasks, actors
        r = np.clip(np.asarray(rewards, dtype=float), 0.0, self.reward_max)
        i = np.minimum((r * self.bins / self.reward_max).astype(np.int64), self.bins - 1)
        self.counts[rr, j, a, i] += 1.0
        self.pulls[rr, j, a] += 1
        self.t[rr, j] += 1
