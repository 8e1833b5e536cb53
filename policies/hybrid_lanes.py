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

import functools
from types import ModuleType

import numpy as np

from policies import compiled
from policies.base import Setting
from policies.lanes import ArgmaxLanes

#: numpy sums fewer terms than this strictly left to right along any axis
_SEQUENTIAL = 8


def fits(d: int, k: int) -> bool:
    """Whether the feature-major layout reproduces the lane-major bits (all sums short)."""
    return d < _SEQUENTIAL and k < _SEQUENTIAL


def compiled_sizes(d: int, k: int) -> bool:
    """Whether :mod:`policies.hybrid_kernel` steps lanes of ``d`` actor and ``k`` shared
    features (``A0``'s inverse in closed form); the numpy code steps the others."""
    return d >= 1 and k in (1, 2)


@functools.cache
def compiled_kernels() -> ModuleType | None:
    """:mod:`policies.hybrid_kernel`, or None where Numba is not installed or fails
    (:func:`policies.compiled.load`)."""
    return compiled.load("policies.hybrid_kernel", "hybrid LinUCB runs")


def _sym_inverse(A: np.ndarray, out: np.ndarray) -> None:
    """``policies.linucb._sym_inverse`` for matrices on the two leading axes ``(k, k, m)``,
    written into ``out`` (not ``A``'s memory)."""
    k = A.shape[0]
    if k == 0:
        return
    if k == 1:
        np.divide(1.0, A, out=out)
        return
    if k == 2:
        a, d = A[0, 0], A[1, 1]
        b = 0.5 * (A[0, 1] + A[1, 0])
        det = a * d - b * b
        np.divide(d, det, out=out[0, 0])
        np.divide(-b, det, out=out[0, 1])
        out[1, 0] = out[0, 1]
        np.divide(a, det, out=out[1, 1])
        return
    from_lanes = np.ascontiguousarray(np.moveaxis(A, -1, 0))  # (m, k, k): one LAPACK call each
    sym = 0.5 * (from_lanes + np.swapaxes(from_lanes, -1, -2))
    eye = np.eye(k)
    inv = np.stack([np.linalg.solve(m, eye) for m in sym]) if len(sym) else sym.copy()
    out[...] = np.moveaxis(inv, 0, -1)


class FeatureMajorHybridLanes(ArgmaxLanes):
    """R lanes of hybrid LinUCB; the model and the symbols of :class:`HybridLanes`.

    Shapes (LT = R * S lane-subtask bandits, n actors): ``A0``, ``A0inv`` (k, k, LT);
    ``b0``, ``beta`` (k, LT); ``Ainv`` (d, d, LT, n); ``C``, ``B`` (d, k, LT, n);
    ``b``, ``Ab`` (d, LT, n): views of two arrays with one row per number, every
    cell's (lane-subtask, actor) in ``_cells`` and every bandit's in ``_bandits``. A
    step's cost at these sizes is its count of numpy calls, so the rows are laid out
    for few calls: a step gathers and scatters each array once, and products that
    share a factor and a summed axis are one product. Row i of ``[Ainv | C | Ab]``
    times ``x_i`` gives ``x^T A^-1``, ``u`` and ``x . A^-1 b`` in one sum over i; row i
    of ``[B | b]`` gives both of Algorithm 2's ``B^T A^-1 B`` and ``b^T A^-1 B``
    (``[A0; b0]`` is one block too). Each element is still the same products summed in
    the same order (a product's operands commute exactly).
    """

    def __init__(
        self,
        setting: Setting,
        R: int,
        alpha: float,
        intercept: bool,
        lam: float = 1.0,
        use_kernel: bool = True,
    ):
        S, n = setting.n_subtasks, setting.n_actors
        k = len(setting.shared_features)
        d = len(setting.actor_features) + bool(intercept)
        # the same bits either way (tests/test_hybrid_lanes.py); compiled, a step is
        # two calls instead of some fifty
        self.kernels = compiled_kernels() if use_kernel and compiled_sizes(d, k) else None
        self.k, self.d, self.n, self.S = k, d, n, S
        self.alpha, self.intercept = alpha, intercept
        self.rr = np.arange(R)
        self._first_bandit = self.rr * S  # + subtask: a lane's bandit
        LT = R * S
        self._scored = d * (d + k + 1)  # the rows of [Ainv | C | Ab], all that scores reads
        rows, bandit_rows = self._scored + d * (k + 1), 2 * k * k + 2 * k
        if self.kernels is not None:
            # stored cell-major for the kernels' scalar loops (hybrid_kernel's docstring);
            # _cells and _bandits are the same feature-major views over that memory
            self._cell_major = np.zeros((LT * n, rows))
            self._bandit_major = np.zeros((LT, bandit_rows))
            self._cells = self._cell_major.T.reshape(rows, LT, n)
            self._bandits = self._bandit_major.T
        else:
            self._cells = np.zeros((rows, LT, n))
            self._bandits = np.zeros((bandit_rows, LT))
        M, Bb = self._cell_blocks(self._cells)
        self.Ainv, self.C, self.Ab = M[:, :d], M[:, d : d + k], M[:, d + k]
        self.B, self.b = Bb[:, :k], Bb[:, k]
        self.A0inv, self.beta, A0b0 = self._bandit_blocks(self._bandits)
        self.A0, self.b0 = A0b0[:k], A0b0[k]
        self.A0[np.arange(k), np.arange(k)] = lam
        self.A0inv[np.arange(k), np.arange(k)] = 1.0 / lam
        self.Ainv[np.arange(d), np.arange(d)] = 1.0 / lam
        self.last_scores = np.zeros((R, n))

    def _cell_blocks(self, cells: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[Ainv | C | Ab]`` ``(d, d + k + 1, ...)`` and ``[B | b]`` ``(d, k + 1, ...)``,
        views of ``cells`` ``(rows, ...)``."""
        d, k, tail = self.d, self.k, cells.shape[1:]
        M = cells[: self._scored].reshape(d, d + k + 1, *tail)
        return M, cells[self._scored :].reshape(d, k + 1, *tail)

    def _bandit_blocks(self, bandits: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``A0inv`` ``(k, k, ...)``, ``beta`` ``(k, ...)`` and ``[A0; b0]`` ``(k + 1, k, ...)``,
        views of ``bandits`` ``(rows, ...)``."""
        k, tail = self.k, bandits.shape[1:]
        A0inv = bandits[: k * k].reshape(k, k, *tail)
        return A0inv, bandits[k * k : k * k + k], bandits[k * k + k :].reshape(k + 1, k, *tail)

    def _features(self, contexts: np.ndarray) -> np.ndarray:
        """``(R, n, d0)`` contexts as ``(d, R, n)``, with the constant 1 if ``intercept``."""
        # transpose, not np.moveaxis: the same view for a tenth of the Python overhead
        X = np.asarray(contexts, dtype=float).transpose(2, 0, 1)
        if self.intercept:
            X = np.concatenate([X, np.ones((1, *X.shape[1:]))])
        return np.ascontiguousarray(X)

    @staticmethod
    def _kernel_inputs(contexts: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # one array type per argument (C order), so one compiled version of each kernel
        return np.ascontiguousarray(contexts, dtype=float), np.ascontiguousarray(z, dtype=float)

    def scores(self, subtasks: np.ndarray, z: np.ndarray, contexts: np.ndarray) -> np.ndarray:
        """Every actor's score ``(R, n)`` for each lane's request."""
        d, k = self.d, self.k
        lt = self._first_bandit + subtasks
        if self.kernels is not None:
            out = np.empty(np.shape(contexts)[:2])
            self.kernels.scores(
                self._cell_major, self._bandit_major, lt, *self._kernel_inputs(contexts, z),
                d, k, bool(self.intercept), float(self.alpha), out,
            )  # fmt: skip
            return out
        X = self._features(contexts)  # (d, R, n)
        zT = np.ascontiguousarray(np.asarray(z, dtype=float).T)  # (k, R)
        R, n = X.shape[1:]
        M = self._cells[: self._scored].take(lt, axis=1).reshape(d, d + k + 1, R, n)
        bandits = self._bandits[: k * k + k].take(lt, axis=1)
        A0inv, beta = bandits[: k * k].reshape(k, k, R), bandits[k * k :]
        # x^T A^-1 (A^-1 symmetric), u = B^T A^-1 x and x . A^-1 b: (d + k + 1, R, n)
        xM = np.add.reduce(X[:, None] * M, axis=0)
        Ax, u, mean = xM[:d], xM[d : d + k], xM[d + k]
        w = zT[:, :, None] - u
        wA = np.add.reduce(w[:, None] * A0inv[:, :, :, None], axis=0)  # (k, R, n)
        s = np.add.reduce(Ax * X, axis=0) + np.add.reduce(wA * w, axis=0)
        np.maximum(s, 0.0, out=s)
        mean += np.add.reduce(zT * beta, axis=0)[:, None]
        mean -= np.add.reduce(u * beta[:, :, None], axis=0)
        return mean + self.alpha * np.sqrt(s, out=s)

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        R, n, d, k = len(self.rr), self.n, self.d, self.k
        lt = self._first_bandit + subtasks
        if self.kernels is not None:
            self.kernels.update(
                self._cell_major, self._bandit_major, lt, *self._kernel_inputs(contexts, z),
                np.asarray(actors, dtype=np.int64), np.asarray(rewards, dtype=float),
                d, k, bool(self.intercept),
            )  # fmt: skip
            return
        cell = lt * n + actors
        chosen = np.asarray(contexts, dtype=float)[self.rr, actors]  # (R, d0)
        x = np.ascontiguousarray(chosen.T)
        if self.intercept:
            x = np.concatenate([x, np.ones((1, R))])
        zT = np.asarray(z, dtype=float).T  # (k, R)
        zr = np.concatenate([zT, np.asarray(rewards, dtype=float)[None]])  # [z; r] (k + 1, R)
        all_cells = self._cells.reshape(len(self._cells), -1)
        cells = all_cells.take(cell, axis=1)  # (rows, R), updated in place below
        bandits = self._bandits.take(lt, axis=1)
        M, Bb = self._cell_blocks(cells)
        Ainv, C = M[:, :d], M[:, d : d + k]
        A0inv, beta, A0b0 = self._bandit_blocks(bandits)
        # Algorithm 2, lines 17-22, in the order of HybridLanes.update_lanes; [A0; b0]
        # and [B | b] step together (B^T A^-1 B with b^T A^-1 B, x z^T with x r)
        A0b0 += np.add.reduce(Bb[:, :, None] * C[:, None, :], axis=0)
        u = np.add.reduce(Ainv * x[None], axis=1)
        xu = np.add.reduce(x * u, axis=0)
        Ainv -= (u[:, None] * u[None, :]) / (1.0 + xu)
        Bb += x[:, None] * zr[None]
        np.add.reduce(Ainv[:, :, None] * Bb[None], axis=1, out=M[:, d:])  # [C | Ab]
        A0b0 += zr[:, None] * zT[None] - np.add.reduce(Bb[:, :, None] * C[:, None, :], axis=0)
        all_cells[:, cell] = cells
        if k:
            _sym_inverse(A0b0[:k], out=A0inv)
            np.add.reduce(A0inv * A0b0[k][None], axis=1, out=beta)
        self._bandits[:, lt] = bandits
