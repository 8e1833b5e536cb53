"""KL-empirical UCB's solver and lane step compiled with Numba, bit for bit the numpy code.

Why compiled: in the numpy solver (:mod:`policies.klucb`) each Newton iteration is a
dozen array calls over a few hundred distributions of 51 support points, and a
study makes thousands of such solves per block; the call overhead and the
temporaries, not the arithmetic, are the cost. Here each distribution is solved
alone in a scalar loop that skips the support points without mass.

Why the bits are the same: every quantity is computed with the same IEEE
operations in the same order as :func:`policies.klucb._row_stats` and
:func:`policies.klucb._bounds` (sums strictly in support order from 0.0; ``np.log``
and ``math.log`` both call the C library's ``log`` for float64 on machines without
AVX-512, ``sqrt`` is exact). A term of a support point without mass is an exact
zero there, and adding a zero changes no partial sum (those are never -0.0), so
skipping it changes nothing. tests/test_klucb_kernel.py checks the bits against
the numpy code and the reference solver.

Numba is optional: importing this module fails where Numba is not installed (a
Python it does not support yet), and :mod:`policies.klucb` then runs its numpy code,
with the same results. The compiled code is cached in ~/.cache/mission-sim/numba (``cache=True``):
compiled once per machine, loaded in ~0.1 s per process after that.
"""

from __future__ import annotations

import math

import numba  # noqa: F401 - the module fails to import, as documented, without Numba
import numpy as np

from policies import compiled

#: error_model="numpy": a division by zero gives inf or nan as in numpy, where the
#: bracket of the iteration then takes over, instead of raising
jit = compiled.jit(error_model="numpy")


@jit
def row_stats(p, N, v, vv, log_gap, gap_below, out, col):
    """``_row_stats`` of the distribution ``p / N`` (``p``: counts or masses)."""
    mean = 0.0
    S2 = 0.0
    A_M = 0.0
    B_M = 0.0
    K = p.shape[0]
    for k in range(K - 1):
        c = p[k]
        if c != 0.0:
            q = c / N
            mean += q * v[k]
            S2 += q * vv[k]
            if gap_below[k] > 0:
                A_M += q * log_gap[k]
                B_M += q / gap_below[k]
    c = p[K - 1]
    pM = 0.0
    if c != 0.0:
        q = c / N
        mean += q * v[K - 1]
        S2 += q * vv[K - 1]
        pM += q
    out[0, col] = mean
    out[1, col] = S2
    out[2, col] = A_M
    out[3, col] = B_M
    out[4, col] = pM


@jit
def solve(p, N, gap, v, v0, stats, col, eps, mu_start, rtol, max_iter, work):
    """``(U, mu)`` of one distribution ``p / N``, as ``_bounds`` computes them.

    ``work`` ``(3, K)``: scratch for the masses, gaps and values of the support points
    with mass, gathered once so that each Newton step divides no count by ``N`` again
    and skips no empty point (the same quotients, summed in the same order).
    """
    mean = stats[0, col]
    S2 = stats[1, col]
    A_M = stats[2, col]
    B_M = stats[3, col]
    pM = stats[4, col]
    K = p.shape[0]
    M = v[K - 1]
    if not eps > 0:
        return mean, math.nan
    if pM >= 1.0:
        return M, math.nan
    f_M = math.inf if pM > 0 else A_M + math.log(B_M)
    if f_M <= eps:
        return M - math.exp(A_M - eps), math.nan
    var = S2 - mean * mean
    if var < 0.0:  # np.maximum(var, 0.0): keeps a nan
        var = 0.0
    s = mean + math.sqrt(var / (2.0 * eps)) - M
    floor = 1e-3 * (M - v0)
    # np.maximum: a nan start stays nan (the comparison is false)
    if s < floor:
        s = floor
    start = mu_start - M
    if math.isfinite(start) and start > 0:
        s = start
    masses, gaps, values = work[0], work[1], work[2]
    m = 0
    for k in range(K):
        c = p[k]
        if c != 0.0:
            masses[m] = c / N
            gaps[m] = gap[k]
            values[m] = v[k]
            m += 1
    lo = 0.0
    hi = math.inf
    for _ in range(max_iter):
        B = 0.0
        C = 0.0
        A = 0.0
        for i in range(m):
            q = masses[i]
            y = gaps[i] + s
            w = q / y
            B += w
            C += w / y
            A += q * math.log(y)
        g = A + math.log(B) - eps
        # np.minimum / np.maximum with s, which is never nan where g is not
        if g < 0 and not hi <= s:
            hi = s
        if g > 0 and not lo >= s:
            lo = s
        fp = B - C / B
        new = s - g / fp
        if not (new > lo and new < hi):
            if math.isfinite(hi):
                if lo > 0:
                    new = math.sqrt(lo * hi) if hi > 4 * lo else 0.5 * (lo + hi)
                else:
                    new = 1e-3 * hi
            else:
                new = 4.0 * s
        done = abs(new - s) <= rtol * new or g == 0
        s = new
        if done:
            break
    den = 0.0
    num = 0.0
    for i in range(m):
        w = masses[i] / (gaps[i] + s)
        den += w
        num += w * values[i]
    return num / den, M + s


@jit
def bounds(P, v, gap, vv, log_gap, gap_below, eps, mu_start, rtol, max_iter, U, mu):
    """:func:`policies.klucb.kl_upper_bounds` of the rows of ``P``."""
    n = P.shape[0]
    stats = np.empty((5, n))
    work = np.empty((3, P.shape[1]))
    for r in range(n):
        row_stats(P[r], 1.0, v, vv, log_gap, gap_below, stats, r)
        U[r], mu[r] = solve(
            P[r], 1.0, gap, v, v[0], stats, r, eps[r], mu_start[r], rtol, max_iter, work
        )


@jit
def select_known(
    known, lane_task, counts, pulls, t, mu, stats, fresh, available, c, sup, scores, actors
):
    """The step of ``KLLanes.select_lanes`` for the lanes without an untried actor."""
    v, gap, vv, log_gap, gap_below = sup[0], sup[1], sup[2], sup[3], sup[4]
    n = pulls.shape[1]
    work = np.empty((3, counts.shape[1]))
    for i in range(known.size):
        lane = known[i]
        task = lane_task[lane]
        log_t = c * math.log(float(t[task]))
        best = -1
        best_score = -math.inf
        for a in range(n):
            cell = task * n + a
            N = float(pulls[task, a])
            N_safe = N if N > 1.0 else 1.0
            if not fresh[cell]:
                row_stats(counts[cell], N_safe, v, vv, log_gap, gap_below, stats, cell)
                fresh[cell] = True
            U, mu_new = solve(
                counts[cell], N_safe, gap, v, v[0], stats, cell, log_t / N_safe,
                mu[cell], 1e-9, 200, work,
            )  # fmt: skip
            if N > 0:
                mu[cell] = mu_new
            score = U if available[lane, a] else -math.inf
            scores[lane, a] = score
            # np.argmax: the first maximum, where the first nan counts as the maximum
            if best < 0 or (best_score == best_score and (score != score or score > best_score)):
                best, best_score = a, score
        actors[lane] = best


def support_arrays(v: np.ndarray) -> np.ndarray:
    """The per-support factors the kernels read, shape ``(5, K)``: ``v``, ``M - v``,
    ``v * v``, ``log(M - v)`` and ``M - v`` where ``v < M`` (0 at ``M``).

    The logs come from numpy, as the numpy solver's do (``_Support.factors``).
    """
    gap = v[-1] - v
    below = gap > 0
    with np.errstate(divide="ignore"):
        log_gap = np.log(np.where(below, gap, 1.0))
    return np.stack([v, gap, v * v, log_gap, np.where(below, gap, 0.0)])


def warm_up() -> None:
    """Load (or compile) every kernel now, with the argument types the policy uses."""
    compiled.warm_up((row_stats, solve, bounds, select_known), _tiny_calls)


def _tiny_calls() -> None:
    sup = support_arrays(np.array([0.5, 1.0]))
    U, mu = np.empty(1), np.empty(1)
    bounds(np.array([[1.0, 0.0]]), *sup, np.ones(1), np.full(1, np.nan), 1e-9, 200, U, mu)
    one = np.zeros(1, dtype=np.int64)
    select_known(
        one, one, np.array([[1.0, 0.0]]), np.ones((1, 1), dtype=np.int64), np.full(1, 2),
        np.full(1, np.nan), np.empty((5, 1)), np.zeros(1, dtype=bool), np.ones((1, 1), dtype=bool),
        1.0, sup, np.empty((1, 1)), np.zeros(1, dtype=np.int64),
    )  # fmt: skip
