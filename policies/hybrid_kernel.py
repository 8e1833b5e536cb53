"""Hybrid LinUCB's lane step (:class:`policies.hybrid_lanes.FeatureMajorHybridLanes`)
compiled with Numba, bit for bit the numpy code.

Why compiled: a step of the feature-major lanes is some fifty numpy calls on arrays of
a few thousand numbers (40 lanes of 20 actors), so the calls, their temporaries and
the gathers and scatters of the state cost more than the arithmetic. Here each lane's
cell is read and written in place, one scalar loop per lane.
The kernels get the state cell-major: one cell's 70-odd numbers lie together, so a
step touches a few cache lines per lane instead of one line per number (feature-major,
a cell's numbers are a row of all the lanes' cells apart: 12 KB at 125 lanes).

Why the bits are the same: every number is the same IEEE operations in the same
order as the numpy code. Its sums all have fewer than 8 terms (``hybrid_lanes.fits``),
which numpy adds strictly left to right from 0.0 (``add.reduce``'s identity), and so
do the loops here; a product's operands commute exactly; ``sqrt`` is exact.
``tests/test_hybrid_lanes.py`` holds the kernel to the numpy code's bits. Only the
sizes the study uses are compiled (``hybrid_lanes.compiled_sizes``: ``k`` shared
features 1 or 2, where the inverse of ``A0`` has a closed form, and ``d`` >= 1); the
numpy code runs the others.

Numba is optional, as for :mod:`policies.klucb_kernel`: this module fails to import
without it, and the lanes then run their numpy code, with the same results.
"""

from __future__ import annotations

import math

import numba  # noqa: F401 - the module fails to import, as documented, without Numba
import numpy as np

from policies import compiled

#: error_model="numpy": a singular A0 gives inf or nan as in numpy, instead of raising
jit = compiled.jit(error_model="numpy")


@jit
def scores(cells, bandits, lt, contexts, z, d, k, intercept, alpha, out):
    """``FeatureMajorHybridLanes.scores`` into ``out`` ``(R, n)``.

    ``cells`` ``(LT * n, rows)`` and ``bandits`` ``(LT, rows)`` are the lanes' state, one
    cell's or bandit's numbers contiguous (``FeatureMajorHybridLanes._cell_major``), ``lt``
    each lane's bandit, ``contexts`` ``(R, n, d0)``, ``z`` ``(R, k)``.
    """
    R, n, d0 = contexts.shape
    width = d + k + 1  # the columns of [Ainv | C | Ab]
    X = np.empty(d)
    xM = np.empty(width)
    w = np.empty(k)
    for r in range(R):
        bandit = lt[r]
        for a in range(n):
            cell = bandit * n + a
            for i in range(d0):
                X[i] = contexts[r, a, i]
            if intercept:
                X[d0] = 1.0
            for c in range(width):  # x^T A^-1, u = B^T A^-1 x and x . A^-1 b
                s = 0.0
                for i in range(d):
                    s += X[i] * cells[cell, i * width + c]
                xM[c] = s
            for q in range(k):
                w[q] = z[r, q] - xM[d + q]
            s1 = 0.0
            for i in range(d):
                s1 += xM[i] * X[i]
            s2 = 0.0
            for q2 in range(k):
                wA = 0.0
                for q1 in range(k):
                    wA += w[q1] * bandits[bandit, q1 * k + q2]  # A0inv[q1, q2]
                s2 += wA * w[q2]
            var = s1 + s2
            if not var > 0.0 and var == var:  # np.maximum(s, 0.0): +0.0, nan stays nan
                var = 0.0
            zb = 0.0  # z . beta
            ub = 0.0  # u . beta
            for q in range(k):
                zb += z[r, q] * bandits[bandit, k * k + q]
            for q in range(k):
                ub += xM[d + q] * bandits[bandit, k * k + q]
            mean = (xM[d + k] + zb) - ub
            out[r, a] = mean + alpha * math.sqrt(var)


@jit
def _bt_c(cells, cell, d, k, p, q):
    """Entry ``(p, q)`` of ``[B | b]^T C`` of one cell, summed over its ``d`` rows in order
    (the update adds it to ``[A0; b0]`` before the cell changes and takes it off after)."""
    scored = d * (d + k + 1)
    s = 0.0
    for i in range(d):
        s += cells[cell, scored + i * (k + 1) + p] * cells[cell, i * (d + k + 1) + d + q]
    return s


@jit
def update(cells, bandits, lt, contexts, z, actors, rewards, d, k, intercept):
    """``FeatureMajorHybridLanes.update_lanes``, in place on ``cells`` and ``bandits``
    (the arguments of :func:`scores`; ``actors`` and ``rewards`` ``(R,)``)."""
    R, n, d0 = contexts.shape
    width = d + k + 1
    scored = d * width  # the rows of [Ainv | C | Ab]; [B | b] follow, d rows of k + 1
    ab = k * k + k  # [A0; b0] ((k + 1) rows of k) follows A0inv (k x k) and beta (k)
    x = np.empty(d)
    zr = np.empty(k + 1)
    u = np.empty(d)
    for r in range(R):
        bandit = lt[r]
        cell = bandit * n + actors[r]
        for i in range(d0):
            x[i] = contexts[r, actors[r], i]
        if intercept:
            x[d0] = 1.0
        for q in range(k):
            zr[q] = z[r, q]
        zr[k] = rewards[r]
        # [A0; b0] += [B | b]^T C, before either changes
        for p in range(k + 1):
            for q in range(k):
                at = ab + p * k + q
                bandits[bandit, at] = bandits[bandit, at] + _bt_c(cells, cell, d, k, p, q)
        for i in range(d):  # u = A^-1 x
            s = 0.0
            for j in range(d):
                s += cells[cell, i * width + j] * x[j]
            u[i] = s
        xu = 0.0
        for i in range(d):
            xu += x[i] * u[i]
        den = 1.0 + xu
        for i in range(d):  # Sherman-Morrison
            for j in range(d):
                cells[cell, i * width + j] = cells[cell, i * width + j] - (u[i] * u[j]) / den
        for i in range(d):  # [B | b] += x [z; r]^T
            for p in range(k + 1):
                at = scored + i * (k + 1) + p
                cells[cell, at] = cells[cell, at] + x[i] * zr[p]
        for i in range(d):  # [C | Ab] = A^-1 [B | b], with the new A^-1, B and b
            for p in range(k + 1):
                s = 0.0
                for j in range(d):
                    s += cells[cell, i * width + j] * cells[cell, scored + j * (k + 1) + p]
                cells[cell, i * width + d + p] = s
        # [A0; b0] += [z; r] z^T - [B | b]^T C, with the new ones
        for p in range(k + 1):
            for q in range(k):
                at = ab + p * k + q
                s = _bt_c(cells, cell, d, k, p, q)
                bandits[bandit, at] = bandits[bandit, at] + (zr[p] * zr[q] - s)
        # A0inv = A0^-1 in closed form (_sym_inverse), then beta = A0^-1 b0
        if k == 1:
            bandits[bandit, 0] = 1.0 / bandits[bandit, ab]
        else:
            a_, d_ = bandits[bandit, ab], bandits[bandit, ab + 3]
            b_ = 0.5 * (bandits[bandit, ab + 1] + bandits[bandit, ab + 2])
            det = a_ * d_ - b_ * b_
            bandits[bandit, 0] = d_ / det
            bandits[bandit, 1] = -b_ / det
            bandits[bandit, 2] = bandits[bandit, 1]
            bandits[bandit, 3] = a_ / det
        b0 = ab + k * k
        for p in range(k):
            s = 0.0
            for q in range(k):
                s += bandits[bandit, p * k + q] * bandits[bandit, b0 + q]
            bandits[bandit, k * k + p] = s


def warm_up() -> None:
    """Load (or compile) the kernels now, with the argument types the lanes use."""
    compiled.warm_up((scores, _bt_c, update), _tiny_calls)


def _tiny_calls() -> None:
    d, k = 2, 2
    cells = np.zeros((1, d * (d + k + 1) + d * (k + 1)))
    bandits = np.zeros((1, 2 * k * k + 2 * k))
    one = np.zeros(1, dtype=np.int64)
    contexts, z = np.ones((1, 1, 1)), np.ones((1, k))
    scores(cells, bandits, one, contexts, z, d, k, True, 1.0, np.empty((1, 1)))
    update(cells, bandits, one, contexts, z, one, np.ones(1), d, k, True)
