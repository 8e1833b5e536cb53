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

from collections.abc import Callable

import numpy as np

from policies.base import Setting
from policies.lanes import OneLane
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec


def _sums(terms: np.ndarray) -> np.ndarray:
    """Sums over axis -2 of a C-contiguous ``(..., K, w)`` array, strictly in order.

    That is the order np.bincount adds a distribution's entries in (from 0.0),
    so a dense layout, support points down axis -2, gives the same bits as a
    sparse one: the extra terms are zeros, which change no partial sum (those are
    never -0.0). NumPy sums along a slow axis naively, element by element (the
    pairwise summation of ``np.sum`` is only along the fast axis), but at
    ``w == 1`` that axis drops out and the sum would become pairwise.
    """
    if terms.shape[-1] > 1:
        return np.add.reduce(terms, axis=-2, initial=0.0)
    K = terms.shape[-2]
    lead = terms.shape[:-2]
    L = int(np.prod(lead, dtype=np.intp))
    which = np.repeat(np.arange(L), K)
    return np.bincount(which, weights=terms.reshape(-1), minlength=L).reshape(*lead, 1)


class _Support:
    """What the solver derives from a support ``v`` alone, computed once per support."""

    def __init__(self, v: np.ndarray):
        self.v = v
        self.M = v[-1]
        self.gap = self.M - v  # >= 0, zero only at the support point M
        self.below = self.gap > 0
        self.top = np.flatnonzero(~self.below)
        self.safe_gap = np.where(self.below, self.gap, 1.0)
        with np.errstate(divide="ignore"):
            # (3, K, 1): one broadcast product gives three of _row_stats' terms
            self.factors = np.stack([v, v * v, np.log(self.safe_gap)])[:, :, None]
        # Zero-mass terms are exact zeros as long as their other factor is finite:
        # always so in the sums of _row_stats when v * v is finite, and in the
        # iteration when moreover mu - M stays above minus the smallest gap of the
        # support points summed and below s_hi, so Y = mu - v is finite and
        # positive. Outside that (never in practice) they are zeroed.
        self.finite = bool(np.isfinite(v * v).all())
        self.s_hi = 2.0**1000 if self.finite else -np.inf


def _row_stats(PT: np.ndarray, sup: _Support) -> np.ndarray:
    """Per-distribution sums that do not depend on the radius, shape ``(5, n)``.

    ``PT`` holds the distributions as columns, shape ``(K, n)``. Rows of the
    result: the mean ``sum p v``, ``sum p v^2``, ``A_M = sum_{v < M} p log(M - v)``,
    ``B_M = sum_{v < M} p / (M - v)`` and the mass ``p(M)`` on ``M``. Each column's
    result depends on that column alone, so a caller may compute some now and
    others later.
    """
    K, n = PT.shape
    terms = np.empty((4, K, n))
    np.multiply(sup.factors, PT, out=terms[:3])
    np.divide(PT, sup.safe_gap[:, None], out=terms[3])
    terms[2:, sup.top] = 0.0
    if not sup.finite:
        np.copyto(terms, 0.0, where=PT == 0.0)
    stats = np.empty((5, n))
    if n > 1:
        np.add.reduce(terms, axis=-2, initial=0.0, out=stats[:4])  # _sums, in place
    else:
        stats[:4] = _sums(terms)
    stats[4] = 0.0
    for k in sup.top:  # in support order, like the other sums
        stats[4] += PT[k]
    return stats


def _bounds(
    stats: np.ndarray,
    interior_columns: Callable[[np.ndarray], np.ndarray],
    sup: _Support,
    eps: np.ndarray,
    mu_start: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_iter: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`kl_upper_bounds` from :func:`_row_stats`.

    ``interior_columns(rows)`` gives the distributions of those rows as columns,
    shape ``(K, len(rows))``, C-contiguous: only the rows without a closed form
    need them.

    What it costs (mars_sol's 125-run block: 500 rows a call, about 240 of them
    interior, K = 50 with mass, 5.3 steps a call, 2,071 calls): under a third of
    the policy's time is the (K, w) arithmetic of the steps (one add, two divides,
    a log, a product and the ordered sums); most of the rest is numpy calls on
    vectors of w numbers, here and in the policy around it, so the code is written
    for few calls rather than for few operations. Most rows converge in the third
    or fourth step; a few need thirty.
    """
    mean, S2, A_M, B_M, pM = stats
    n = mean.size
    M = sup.M
    U = mean.copy()
    mu = np.full(n, np.nan)
    positive = eps > 0
    at_top = positive & (pM >= 1.0)
    U[at_top] = M
    open_ = positive & ~at_top
    # the closed form on every row, kept on the boundary rows (one copy, not
    # three boolean gathers): the others may overflow, harmlessly
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        f_M = np.where(pM > 0, np.inf, A_M + np.log(B_M))
        boundary = open_ & (f_M <= eps)
        np.copyto(U, M - np.exp(A_M - eps), where=boundary)
    interior = np.flatnonzero(open_ & ~boundary)
    if interior.size == 0:
        return U, mu

    m = interior.size
    Pi = interior_columns(interior)
    vi, gi = sup.v, sup.gap
    mean_i, S2_i, _, _, pM_i = stats.take(interior, axis=1)
    # M's terms are zeros when no interior row has mass there (always, in the
    # policy): dropping them keeps every sum's bits and every Y = mu - v positive
    if not np.logical_or.reduce(pM_i > 0):
        Pi, vi, gi = Pi[:-1], vi[:-1], gi[:-1]  # leading rows: still C-contiguous
    Kc = Pi.shape[0]
    gap = gi[:, None]  # broadcast against the working set's s in every step
    s_lo = -gi.min()  # 0 with M kept, below 0 without
    ei = eps[interior]
    # start: the asymptotic root f(mu) ~ var / (2 (mu - mean)^2), or the caller's
    var = S2_i - mean_i**2
    s = mean_i + np.sqrt(np.maximum(var, 0.0) / (2.0 * ei)) - M
    s = np.maximum(s, 1e-3 * (M - sup.v[0]))
    if mu_start is not None:
        start = np.asarray(mu_start, dtype=float)[interior] - M
        good = np.isfinite(start) & (start > 0)
        s = np.where(good, start, s)

    # Work arrays are carved C-contiguous out of flat buffers, at the working
    # set's width w: ufuncs then run as one flat loop. A step's cost here is as
    # much its count of numpy calls as its arithmetic, so a step makes few: the
    # views are made when w changes, results go to out= buffers, the bracket moves
    # in place (where=), and the per-row state (s, lo, hi, eps) is one (4, w)
    # array, shrunk by one take.
    Yflat, Tflat, Sums = np.empty(Kc * m), np.empty(3 * Kc * m), np.empty(3 * m)
    state = np.empty((4, m))
    # lo = 0: f(M + lo) > eps holds at 0 for interior rows; hi = inf: no bound yet
    state[0], state[1], state[2], state[3] = s, 0.0, np.inf, ei
    # s >= 0 throughout (every step stays in [lo, hi] or grows s), so only s = 0
    # can fall below s_lo, and only when M, gap 0, is kept
    check_lo = s_lo >= 0.0
    s_hi = sup.s_hi

    # The rows still iterating form a shrinking working set: each row's arithmetic
    # is the same whatever the others do, so dropping converged rows keeps every bit,
    # and so does keeping them, finished (alive False: never read again). The set
    # shrinks once a quarter of it is finished (a take costs several steps' calls
    # at a few rows); a last row keeps a finished one beside it: at w = 1 the sums
    # would leave numpy's reduce for np.bincount (see _sums), several calls more.
    s_final = np.empty(m)
    rows = np.arange(m)
    Pa = Pi
    alive = None  # None: every row of the working set is still iterating
    w = 0
    # One errstate for the whole loop (entering one costs as much as a step here);
    # it silences the divisions of a degenerate Newton step, which the bracket
    # then replaces, as the narrower contexts of the reference did.
    with np.errstate(divide="ignore", invalid="ignore"):
        for _ in range(max_iter):
            if Pa.shape[1] != w:
                w = Pa.shape[1]
                Y = Yflat[: Kc * w].reshape(Kc, w)
                terms = Tflat[: 3 * Kc * w].reshape(3, Kc, w)
                sums = Sums[: 3 * w].reshape(3, w)
                t0, t1, t2 = terms
                B, C, A = sums
                s, lo, hi, ea = state
            np.add(gap, s, out=Y)
            if not (
                np.maximum.reduce(s) < s_hi and (not check_lo or np.minimum.reduce(s) > s_lo)
            ):  # nan fails too
                np.copyto(Y, 1.0, where=Pa == 0.0)  # zero masses: terms 0, never nan
            np.divide(Pa, Y, out=t0)
            np.divide(t0, Y, out=t1)
            np.multiply(Pa, np.log(Y, out=Y), out=t2)  # Y is not read again
            if w > 1:
                np.add.reduce(terms, axis=1, out=sums, initial=0.0)  # in order (_sums)
            else:
                sums[...] = _sums(terms)
            g = np.log(B)
            g += A  # A + log(B): the same sum
            g -= ea
            np.minimum(hi, s, out=hi, where=g < 0)
            np.maximum(lo, s, out=lo, where=g > 0)
            # new = s - g / (B - C / B), in C's memory; B - C/B < 0 unless p is a
            # point mass, excluded above
            np.divide(C, B, out=C)
            np.subtract(B, C, out=C)
            np.divide(g, C, out=C)
            new = np.subtract(s, C, out=C)
            inside = new > lo
            inside &= new < hi
            if not np.logical_and.reduce(inside):
                finite_hi = np.isfinite(hi)
                geometric = np.sqrt(lo * np.where(finite_hi, hi, 1.0))
                bisect = np.where(
                    lo > 0, np.where(hi > 4 * lo, geometric, 0.5 * (lo + hi)), 1e-3 * hi
                )
                new = np.where(inside, new, np.where(finite_hi, bisect, 4.0 * s))
            step = np.subtract(new, s, out=A)  # A and B are not read again
            done = np.abs(step, out=step) <= np.multiply(new, rtol, out=B)
            done |= g == 0
            np.copyto(s, new)
            if alive is not None:
                done &= alive
            if np.logical_or.reduce(done):
                s_final[rows[done]] = s[done]
                left = ~done if alive is None else alive & ~done
                going = np.flatnonzero(left)
                if going.size == 0:
                    break
                if going.size == 1 and w <= 2:
                    alive = left  # already the last row and a finished one
                elif 4 * going.size > 3 * w:
                    alive = left
                else:
                    alive = None
                    if going.size == 1:
                        going = np.append(going, done.argmax())
                        alive = np.array([True, False])
                    rows, state = rows.take(going), state.take(going, axis=1)
                    Pa = Pa.take(going, axis=1)
                    w = 0  # new state: new views, even at the same width
        else:
            keep = slice(None) if alive is None else alive
            s_final[rows[keep]] = state[0, keep]
    s = s_final
    Y = Yflat.reshape(Kc, m)
    np.add(gap, s, out=Y)
    if not (np.maximum.reduce(s) < s_hi and (not check_lo or np.minimum.reduce(s) > s_lo)):
        np.copyto(Y, 1.0, where=Pi == 0.0)
    terms = Tflat[: 2 * Pi.size].reshape(2, *Pi.shape)
    np.divide(Pi, Y, out=terms[0])
    np.multiply(terms[0], vi[:, None], out=terms[1])
    den, num = _sums(terms)
    # sum q_i v_i with q = W / sum W: no cancellation, unlike mu - 1/B
    U[interior] = num / den
    mu[interior] = M + s
    return U, mu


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

    Each row's result depends on that row alone, bit for bit, so many runs can
    share one call (policies.lanes).
    """
    P = np.atleast_2d(np.asarray(P, dtype=float))
    eps = np.broadcast_to(np.asarray(eps, dtype=float), P.shape[:1])
    v = np.asarray(v, dtype=float)
    sup = _Support(v)
    # distributions as columns, so that sums over the support run down the slow axis
    PT = np.ascontiguousarray(P.T)
    return _bounds(
        _row_stats(PT, sup),
        lambda rows: np.take(PT, rows, axis=1),
        sup,
        eps,
        mu_start,
        rtol,
        max_iter,
    )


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
    """R lanes of KL-empirical UCB; state arrays carry a leading lane axis.

    ``counts`` must change through :meth:`update_lanes` only: the solver's
    radius-free sums of each distribution are kept until its counts change.
    """

    def __init__(
        self,
        setting: Setting,
        R: int,
        c: float,
        reward_max: float,
        bins: int,
    ):
        S, n = setting.n_subtasks, setting.n_actors
        self.c, self.reward_max, self.bins = c, float(reward_max), bins
        width = self.reward_max / bins
        self.support = np.append((np.arange(bins) + 0.5) * width, self.reward_max)
        self._support = _Support(self.support)
        self.counts = np.zeros((R, S, n, bins + 1))
        self.pulls = np.zeros((R, S, n), dtype=np.int64)
        self.t = np.ones((R, S), dtype=np.int64)
        self.mu = np.full((R, S, n), np.nan)  # previous dual solutions, warm starts
        self.last_scores = np.full((R, n), np.inf)
        self.rr = np.arange(R)
        # _row_stats of each (lane, subtask, actor) distribution, flat, valid where
        # fresh: an update changes one distribution per lane, the others are reused
        self.stats = np.empty((5, R * S * n))
        self.fresh = np.zeros(R * S * n, dtype=bool)
        self._actor_cells = np.arange(n)
        self._everyone = np.ones((R, n), dtype=bool)

    def _columns(self, cells: np.ndarray, N: np.ndarray) -> np.ndarray:
        """The distributions of flat cells (pulls ``N``) as C-contiguous columns ``(K, cells)``."""
        counts = self.counts.reshape(-1, self.bins + 1).take(cells, axis=0)
        return np.divide(counts.T, N, out=np.empty(counts.shape[::-1]))

    def _refresh(self, cells: np.ndarray, N: np.ndarray) -> None:
        """Recompute the cached distributions of flat cells (pulls ``N``, all >= 1) and their sums."""
        self.stats[:, cells] = _row_stats(self._columns(cells, N), self._support)
        self.fresh[cells] = True

    def _solve(self, lane_task: np.ndarray, N: np.ndarray, N_safe: np.ndarray) -> np.ndarray:
        """The indices ``(len(lane_task), n)`` of those bandits' actors, pulled ``N``
        times (``N_safe`` where zero counts as one); keeps the tried actors' duals."""
        n = N.shape[1]
        cells = ((lane_task * n)[:, None] + self._actor_cells).ravel()
        eps = self.c * np.log(self.t.reshape(-1).take(lane_task))[:, None] / N_safe
        stale = np.flatnonzero(~self.fresh[cells])
        if stale.size:
            self._refresh(cells[stale], N_safe.ravel()[stale])
        mu_flat = self.mu.reshape(-1)
        U, mu = _bounds(
            self.stats.take(cells, axis=1),
            lambda rows: self._columns(cells[rows], N_safe.ravel()[rows]),
            self._support,
            eps.ravel(),
            mu_start=mu_flat[cells],
        )
        if N is N_safe:
            mu_flat[cells] = mu
        else:
            tried = np.flatnonzero(N.ravel() > 0)
            mu_flat[cells[tried]] = mu[tried]
        return U.reshape(-1, n)

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        S, n = self.pulls.shape[1:]
        lane_task = self.rr * S + subtasks  # flat (lane, subtask)
        pulls = self.pulls.reshape(-1, n).take(lane_task, axis=0)  # (R, n)
        untried = pulls == 0
        if available is None and not np.logical_or.reduce(untried, axis=None):
            # the usual case: every actor available and tried (N >= 1) in every lane
            N = pulls.astype(float)
            scores = self._solve(lane_task, N, N)
            self.last_scores = scores
            return scores.argmax(axis=1), np.ones(len(scores))
        if available is None:
            available = self._everyone
        else:
            untried &= available
        exploring = np.logical_or.reduce(untried, axis=1)
        scores = np.where(untried, np.inf, -np.inf)
        actors = untried.argmax(axis=1)  # lowest-index untried available actor
        known = np.flatnonzero(~exploring)
        if known.size:
            N = pulls[known].astype(float)  # (m, n), all >= 1 where available
            U = self._solve(lane_task[known], N, np.maximum(N, 1.0))
            U = np.where(available[known], U, -np.inf)
            scores[known] = U
            # ties: lowest index (argmax returns the first maximum)
            actors[known] = U.argmax(axis=1)
        self.last_scores = scores
        return actors, np.ones(len(actors))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        rr, j, a = self.rr, subtasks, actors
        # np.clip's values through its two ufuncs, without its Python wrapper
        r = np.minimum(np.maximum(np.asarray(rewards, dtype=float), 0.0), self.reward_max)
        i = np.minimum((r * self.bins / self.reward_max).astype(np.int64), self.bins - 1)
        S, n = self.pulls.shape[1:]
        lane_task = rr * S + j
        cell = lane_task * n + a  # flat (lane, subtask, actor): one index array, not three
        self.counts.reshape(-1)[cell * (self.bins + 1) + i] += 1.0
        self.pulls.reshape(-1)[cell] += 1
        self.fresh[cell] = False
        self.t.reshape(-1)[lane_task] += 1
