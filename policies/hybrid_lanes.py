"""Hybrid LinUCB lanes laid out feature-major: the same numbers, far fewer slow loops.

:class:`policies.linucb.HybridLanes` keeps its state lane-major, ``(R, S, n, d, d)``,
so every product and every sum runs numpy's inner loop over a trailing axis of 2 to
4 elements, and a step of 128 lanes costs about as much as 2,000 separate tiny loops.
Here the feature axes come first and the cells (lane, subtask, actor) last, so every
ufunc runs one long contiguous loop over the lanes.

Bit for bit the same as the lane-major code: each element is the same sequence of
multiplications and additions. A sum over fewer than 8 terms is a plain left-to-right
sum in numpy whatever the axis (its pairwise summation starts only at 8 terms along
the fast axis), so moving the summed axis changes no bit. :func:`fits` says when
that holds; ``HybridLanes`` is used otherwise. ``tests/test_hybrid_lanes.py`` holds
the two layouts to the same bits.
"""

from __future__ import annotations

import numpy as np

from policies.base import Setting
from policies.lanes import ArgmaxLanes

#: numpy sums fewer terms than this strictly left to right along any axis
_SEQUENTIAL = 8


def fits(d: int, k: int) -> bool:
    """Whether the feature-major layout reproduces the lane-major bits (all sums short)."""
    return d < _SEQUENTIAL and k < _SEQUENTIAL


def _sym_inverse(A: np.ndarray) -> np.ndarray:
    """``policies.linucb._sym_inverse`` for matrices on the two leading axes ``(k, k, m)``."""
    k = A.shape[0]
    if k == 0:
        return A.copy()
    if k == 1:
        return 1.0 / A
    if k == 2:
        a, d = A[0, 0], A[1, 1]
        b = 0.5 * (A[0, 1] + A[1, 0])
        det = a * d - b * b
        out = np.empty_like(A)
        out[0, 0] = d / det
        out[0, 1] = out[1, 0] = -b / det
        out[1, 1] = a / det
        return out
    from_lanes = np.ascontiguousarray(np.moveaxis(A, -1, 0))  # (m, k, k): one LAPACK call each
    sym = 0.5 * (from_lanes + np.swapaxes(from_lanes, -1, -2))
    eye = np.eye(k)
    inv = np.stack([np.linalg.solve(m, eye) for m in sym]) if len(sym) else sym.copy()
    return np.ascontiguousarray(np.moveaxis(inv, 0, -1))


class FeatureMajorHybridLanes(ArgmaxLanes):
    """R lanes of hybrid LinUCB; the model and the symbols of :class:`HybridLanes`.

    Shapes (LT = R * S lane-subtask bandits, n actors): ``A0``, ``A0inv`` (k, k, LT);
    ``b0``, ``beta`` (k, LT); ``Ainv`` (d, d, LT, n); ``C``, ``B`` (d, k, LT, n);
    ``b``, ``Ab`` (d, LT, n).
    """

    def __init__(self, setting: Setting, R: int, alpha: float, intercept: bool, lam: float = 1.0):
        S, n = setting.n_subtasks, setting.n_actors
        k = len(setting.shared_features)
        d = len(setting.actor_features) + bool(intercept)
        self.k, self.d, self.n, self.S = k, d, n, S
        self.alpha, self.intercept = alpha, intercept
        self.rr = np.arange(R)
        LT = R * S
        self.A0 = np.zeros((k, k, LT))
        self.A0[np.arange(k), np.arange(k)] = lam
        self.A0inv = np.zeros((k, k, LT))
        self.A0inv[np.arange(k), np.arange(k)] = 1.0 / lam
        self.b0 = np.zeros((k, LT))
        self.beta = np.zeros((k, LT))
        self.Ainv = np.zeros((d, d, LT, n))
        self.Ainv[np.arange(d), np.arange(d)] = 1.0 / lam
        self.C = np.zeros((d, k, LT, n))
        self.B = np.zeros((d, k, LT, n))
        self.b = np.zeros((d, LT, n))
        self.Ab = np.zeros((d, LT, n))
        self.last_scores = np.zeros((R, n))

    def _features(self, contexts: np.ndarray) -> np.ndarray:
        """``(R, n, d0)`` contexts as ``(d, R, n)``, with the constant 1 if ``intercept``."""
        X = np.moveaxis(np.asarray(contexts, dtype=float), -1, 0)
        if self.intercept:
            X = np.concatenate([X, np.ones((1, *X.shape[1:]))])
        return np.ascontiguousarray(X)

    def scores(self, subtasks: np.ndarray, z: np.ndarray, contexts: np.ndarray) -> np.ndarray:
        """Every actor's score ``(R, n)`` for each lane's request."""
        lt = self.rr * self.S + subtasks
        X = self._features(contexts)  # (d, R, n)
        zT = np.ascontiguousarray(np.asarray(z, dtype=float).T)  # (k, R)
        Ainv = self.Ainv.take(lt, axis=2)  # (d, d, R, n)
        C = self.C.take(lt, axis=2)  # (d, k, R, n)
        beta = self.beta.take(lt, axis=1)  # (k, R)
        A0inv = self.A0inv.take(lt, axis=2)  # (k, k, R)
        Xc = X[:, None]
        Ax = np.add.reduce(Xc * Ainv, axis=0)  # (d, R, n)
        u = np.add.reduce(Xc * C, axis=0)  # (k, R, n)
        w = zT[:, :, None] - u
        wA = np.add.reduce(w[:, None] * A0inv[:, :, :, None], axis=0)  # (k, R, n)
        s = np.add.reduce(Ax * X, axis=0) + np.add.reduce(wA * w, axis=0)
        np.maximum(s, 0.0, out=s)
        mean = np.add.reduce(X * self.Ab.take(lt, axis=1), axis=0)
        mean += np.add.reduce(zT * beta, axis=0)[:, None]
        mean -= np.add.reduce(u * beta[:, :, None], axis=0)
        return mean + self.alpha * np.sqrt(s, out=s)

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        R, n, d, k = len(self.rr), self.n, self.d, self.k
        lt = self.rr * self.S + subtasks
        cell = lt * n + actors
        chosen = np.asarray(contexts, dtype=float)[self.rr, actors]  # (R, d0)
        x = np.ascontiguousarray(chosen.T)
        if self.intercept:
            x = np.concatenate([x, np.ones((1, R))])
        zT = np.ascontiguousarray(np.asarray(z, dtype=float).T)  # (k, R)
        r = np.asarray(rewards, dtype=float)
        cells = self.Ainv.shape[2] * n
        Ainv_all = self.Ainv.reshape(d, d, cells)
        B_all, C_all = self.B.reshape(d, k, cells), self.C.reshape(d, k, cells)
        b_all, Ab_all = self.b.reshape(d, cells), self.Ab.reshape(d, cells)
        Ainv, B, C = (m.take(cell, axis=-1) for m in (Ainv_all, B_all, C_all))
        b = b_all.take(cell, axis=-1)
        A0, b0 = self.A0.take(lt, axis=-1), self.b0.take(lt, axis=-1)
        # Algorithm 2, lines 17-22, in the order of HybridLanes.update_lanes
        A0 += np.add.reduce(B[:, :, None] * C[:, None, :], axis=0)  # B^T A^-1 B
        b0 += np.add.reduce(C * b[:, None], axis=0)  # B^T A^-1 b
        u = np.add.reduce(Ainv * x[None], axis=1)
        xu = np.add.reduce(x * u, axis=0)
        Ainv -= (u[:, None] * u[None, :]) / (1.0 + xu)
        B += x[:, None] * zT[None]
        b += r * x
        C = np.add.reduce(Ainv[:, :, None] * B[None], axis=1)
        Ab = np.add.reduce(Ainv * b[None], axis=1)
        A0 += zT[:, None] * zT[None] - np.add.reduce(B[:, :, None] * C[:, None, :], axis=0)
        b0 += r * zT - np.add.reduce(C * b[:, None], axis=0)
        Ainv_all[:, :, cell], B_all[:, :, cell], b_all[:, cell] = Ainv, B, b
        C_all[:, :, cell], Ab_all[:, cell] = C, Ab
        self.A0[:, :, lt], self.b0[:, lt] = A0, b0
        if k:
            A0inv = _sym_inverse(A0)
            self.A0inv[:, :, lt] = A0inv
            self.beta[:, lt] = np.add.reduce(A0inv * b0[None], axis=1)
