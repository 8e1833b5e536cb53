"""LinUCB selectors: Li, Chu, Langford and Schapire 2010, and discounted LinUCB.

Li, Chu, Langford, Schapire, "A contextual-bandit approach to personalized news
article recommendation", WWW 2010: Algorithm 1 (disjoint linear models) and
Algorithm 2 (hybrid linear models). Russac, Vernade, Cappé, "Weighted linear
bandits for non-stationary environments", NeurIPS 2019 (D-LinUCB).

Every policy keeps one independent bandit per subtask type (``Request.subtask``).
The per-arm matrices of all actors are stacked into ``(n_subtasks, n_actors, d, d)``
arrays so that the scores of all actors come out of one batched numpy step; the
inverses are kept up to date by rank-one (Sherman-Morrison) updates, never by a
fresh inverse per decision. ``update`` reads only the chosen actor's row of
``request.contexts`` (what a ledger holds, see :mod:`policies.warmstart`).
"""

from __future__ import annotations

import numpy as np

from policies.base import Setting
from policies.lanes import ArgmaxLanes, OneLane
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept


class RidgeLanes:
    """Per-arm ridge regressions for R lanes, one set per subtask type (the disjoint model).

    For lane r, bandit ``j`` and arm ``a``: ``A = lam * I + sum x x^T``, ``b = sum r x``,
    ``theta = A^-1 b``; ``Ainv`` (R, S, n, d, d) is maintained by Sherman-Morrison
    updates. Products are element-wise multiplications summed along one axis, so a
    lane's numbers do not depend on how many lanes there are.
    """

    def __init__(self, R: int, n_subtasks: int, n_actors: int, d: int, lam: float) -> None:
        self.rr = np.arange(R)
        self.Ainv = np.broadcast_to(np.eye(d) / lam, (R, n_subtasks, n_actors, d, d)).copy()
        self.b = np.zeros((R, n_subtasks, n_actors, d))
        self.theta = np.zeros((R, n_subtasks, n_actors, d))

    def mean(self, subtasks: np.ndarray, X: np.ndarray) -> np.ndarray:
        """``x_a . theta_a`` for every lane and arm; ``X`` is (R, n, d)."""
        return (X * self.theta[self.rr, subtasks]).sum(axis=-1)

    def mean_and_variance(
        self, subtasks: np.ndarray, X: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """``x_a . theta_a`` and ``x_a^T A_a^-1 x_a`` for every lane and arm, (R, n) each."""
        Ax = (X[..., :, None] * self.Ainv[self.rr, subtasks]).sum(axis=-2)
        var = (Ax * X).sum(axis=-1)
        # Ainv is positive definite; a negative value is rounding only
        np.maximum(var, 0.0, out=var)
        return self.mean(subtasks, X), var

    def update(
        self, subtasks: np.ndarray, actors: np.ndarray, x: np.ndarray, r: np.ndarray
    ) -> None:
        """One observation per lane: features ``x`` (R, d) of the chosen arm, reward ``r``."""
        idx = (self.rr, subtasks, actors)
        Ainv = self.Ainv[idx]
        u = (Ainv * x[:, None, :]).sum(axis=-1)
        xu = (x * u).sum(axis=-1)
        # u u^T is exactly symmetric, so Ainv stays exactly symmetric
        Ainv -= (u[:, :, None] * u[:, None, :]) / (1.0 + xu)[:, None, None]
        b = self.b[idx] + np.asarray(r, dtype=float)[:, None] * x
        self.Ainv[idx], self.b[idx] = Ainv, b
        self.theta[idx] = (Ainv * b[:, None, :]).sum(axis=-1)


def masked_argmax(scores: np.ndarray, available: np.ndarray | None) -> np.ndarray:
    """Per lane, the best available actor; ties go to the lowest index."""
    if available is not None:
        scores = np.where(available, scores, -np.inf)
    return scores.argmax(axis=1)


@register("linucb_disjoint")
class LinUCBDisjoint(OneLane, LearningSelector):
    """Disjoint LinUCB (Li et al. 2010, Algorithm 1): one ridge model per actor and subtask.

    The features of actor a are its context row ``request.contexts[a]`` only (the
    shared context ``z`` is not used: it is the same for every actor, so it cannot
    change which actor is best under a per-actor model without interactions), plus
    a constant 1 if ``intercept``. Ridge prior (``A_a = lambda_ I``, ``b_a = 0``).
    Score ``x . theta_a + alpha * sqrt(x^T A_a^-1 x)``. Runs in lanes.

    Parameters:
        alpha: width of the confidence bound (exploration), default 1.0.
        lambda_: ridge regularisation (the prior's ``A_a = lambda_ I``), default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self,
        alpha: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
        lambda_: float = 1.0,
    ):
        self.alpha = alpha
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> DisjointLanes:
        return DisjointLanes(
            settings[0], len(settings), self.alpha, self.intercept, float(self.lambda_)
        )


class DisjointLanes:
    def __init__(self, setting: Setting, R: int, alpha: float, intercept: bool, lam: float = 1.0):
        d = len(setting.actor_features) + bool(intercept)
        self.model = RidgeLanes(R, setting.n_subtasks, setting.n_actors, d, lam)
        self.alpha, self.intercept = alpha, intercept
        self.last_scores = np.zeros((R, setting.n_actors))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        X = with_intercept(contexts, self.intercept)
        mean, var = self.model.mean_and_variance(subtasks, X)
        self.last_scores = mean + self.alpha * np.sqrt(var, out=var)
        return masked_argmax(self.last_scores, available), np.ones(len(mean))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        x = with_intercept(contexts[self.model.rr, actors], self.intercept)
        self.model.update(subtasks, actors, x, rewards)


@register("linucb_hybrid")
class LinUCBHybrid(OneLane, LearningSelector):
    """Hybrid LinUCB (Li et al. 2010, Algorithm 2): shared beta on z plus theta per actor.

    Model ``E[r] = z . beta + x_a . theta_a`` with shared features ``z = request.z``
    (the same for every actor) and per-actor features ``x_a = request.contexts[a]``
    (plus a constant 1 if ``intercept``), one independent bandit per subtask type,
    ridge prior (``A0 = lambda_ I_k``, ``A_a = lambda_ I_d``, ``B_a = 0``; identity by default). Score as in the
    paper, ``z.beta + x.theta_a + alpha * sqrt(s_a)``; the variance term ``s_a`` is
    evaluated as ``(z - u)^T A0^-1 (z - u) + x^T A_a^-1 x`` with
    ``u = B_a^T A_a^-1 x``, which is the paper's four-term expression regrouped.
    ``A_a^-1`` is updated by Sherman-Morrison; ``A0`` (k x k, not a rank-one
    update) is re-inverted once per update, never per decision. After ``select``
    the scores of all actors are in ``last_scores``. Runs in lanes
    (:mod:`policies.lanes`): the scalar selector is one lane.

    Parameters:
        alpha: width of the confidence bound (exploration), default 1.0.
        intercept: append a constant 1 to the per-actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
        lambda_: ridge regularisation of both blocks (``A0 = lambda_ I_k``,
            ``A_a = lambda_ I_d``), default 1.0 (the paper's identity prior).
    """

    def __init__(
        self,
        alpha: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
        lambda_: float = 1.0,
    ):
        self.alpha = alpha
        self.intercept = intercept
        self.prior = prior
        self.lambda_ = lambda_

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> HybridLanes:
        return HybridLanes(
            settings[0], len(settings), self.alpha, self.intercept, float(self.lambda_)
        )


def _sym_inverse(A: np.ndarray, out: np.ndarray) -> None:
    """Inverses of small symmetric positive definite matrices on the two leading axes
    ``(k, k, m)``, written into ``out`` (not ``A``'s memory).

    ``A`` is symmetrised first (``B^T C`` is symmetric only up to rounding). Closed
    form for k <= 2 (the usual case), element-wise so that each matrix's result is
    independent of the others; LAPACK (one matrix at a time) otherwise.
    """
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


#: numpy adds fewer terms than this strictly left to right, along any axis
_SEQUENTIAL = 8


def _sum(terms: np.ndarray, axis: int, out: np.ndarray | None = None) -> np.ndarray:
    """``np.add.reduce(terms, axis)`` in an order that does not depend on the other axes.

    Along a leading axis numpy adds left to right, element by element, but where the
    axes after it have one element in all (one lane, one actor) the summed axis is the
    fast one and numpy sums it pairwise from 8 terms on: a lane alone would then round
    differently from the same lane in a block. Runs of fewer than 8 terms are added
    left to right either way, so a long axis is summed a run at a time, and the runs'
    sums added in order.
    """
    m = terms.shape[axis]
    if m < _SEQUENTIAL:
        return np.add.reduce(terms, axis=axis, out=out)
    step = _SEQUENTIAL - 1
    lead = (slice(None),) * axis
    total = np.add.reduce(terms[(*lead, slice(0, step))], axis=axis)
    for start in range(step, m, step):
        total += np.add.reduce(terms[(*lead, slice(start, start + step))], axis=axis)
    if out is None:
        return total
    out[...] = total
    return out


class HybridLanes(ArgmaxLanes):
    """R lanes of hybrid LinUCB (the model of :class:`LinUCBHybrid`), laid out feature-major.

    Shapes (LT = R * S lane-subtask bandits, n actors, k shared and d actor features):
    ``A0``, ``A0inv`` (k, k, LT); ``b0``, ``beta`` (k, LT); ``Ainv`` (d, d, LT, n);
    ``C = A_a^-1 B_a``, ``B`` (d, k, LT, n); ``b``, ``Ab = A_a^-1 b_a`` (d, LT, n):
    views of two arrays with one row per number, every cell's (lane-subtask, actor)
    in ``_cells`` and every bandit's in ``_bandits``. The feature axes come first and
    the cells last, so every ufunc runs one long contiguous loop over the lanes (laid
    out lane-major, a step of 128 lanes cost as much as 2,000 tiny loops over 2 to 4
    features). A step's cost at these sizes is its count of numpy calls, so the rows
    are laid out for few calls: a step gathers and scatters each array once, and
    products that share a factor and a summed axis are one product. Row i of
    ``[Ainv | C | Ab]`` times ``x_i`` gives ``x^T A^-1``, ``u`` and ``x . A^-1 b`` in
    one sum over i; row i of ``[B | b]`` gives both of Algorithm 2's ``B^T A^-1 B``
    and ``b^T A^-1 B`` (``[A0; b0]`` is one block too). Every sum is :func:`_sum`'s (left
    to right), so a lane's numbers do not depend on how many lanes there are.
    """

    def __init__(self, setting: Setting, R: int, alpha: float, intercept: bool, lam: float = 1.0):
        S, n = setting.n_subtasks, setting.n_actors
        k = len(setting.shared_features)
        d = len(setting.actor_features) + bool(intercept)
        self.k, self.d, self.n, self.S = k, d, n, S
        self.alpha, self.intercept = alpha, intercept
        self.rr = np.arange(R)
        # numpy's own sum where every sum is short: the same order, one call fewer
        self._add = np.add.reduce if max(d, k) < _SEQUENTIAL else _sum
        self._first_bandit = self.rr * S  # + subtask: a lane's bandit
        LT = R * S
        self._scored = d * (d + k + 1)  # the rows of [Ainv | C | Ab], all that scores reads
        self._cells = np.zeros((self._scored + d * (k + 1), LT, n))
        self._bandits = np.zeros((2 * k * k + 2 * k, LT))
        M, Bb = self._cell_blocks(self._cells)
        self.Ainv, self.C, self.Ab = M[:, :d], M[:, d : d + k], M[:, d + k]
        self.B, self.b = Bb[:, :k], Bb[:, k]
        self.A0inv, self.beta, A0b0 = self._bandit_blocks(self._bandits)
        self.A0, self.b0 = A0b0[:k], A0b0[k]
        self.A0[np.arange(k), np.arange(k)] = lam
        self.A0inv[np.arange(k), np.arange(k)] = 1.0 / lam
        self.Ainv[np.arange(d), np.arange(d)] = 1.0 / lam
        self.last_scores = np.zeros((R, n))
        # an update's gathered rows, [z; r], x and products: buffers and views made
        # once (at these sizes a view or a temporary costs what its arithmetic does)
        self._all_cells = self._cells.reshape(len(self._cells), -1)  # (rows, LT * n)
        self._u_cells = np.empty((len(self._cells), R))
        self._u_bandits = np.empty((len(self._bandits), R))
        d0 = d - bool(intercept)
        self._x = np.ones((d, R))  # row d0 stays 1: the intercept
        self._x_in = self._x[:d0].T  # (R, d0)
        self._zr = np.empty((k + 1, R))
        self._BC = np.empty((d, k + 1, k, R))
        self._BCsum = np.empty((k + 1, k, R))
        self._zz = np.empty((k + 1, k, R))
        self._dd = np.empty((d, d, R))
        self._u = np.empty((d, R))
        self._xu = np.empty((d, R))
        self._den = np.empty(R)
        self._xzr = np.empty((d, k + 1, R))
        self._ABb = np.empty((d, d, k + 1, R))
        self._kk = np.empty((k, k, R))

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

    def scores(self, subtasks: np.ndarray, z: np.ndarray, contexts: np.ndarray) -> np.ndarray:
        """Every actor's score ``(R, n)`` for each lane's request."""
        d, k, add = self.d, self.k, self._add
        lt = self._first_bandit + subtasks
        X = self._features(contexts)  # (d, R, n)
        zT = np.ascontiguousarray(np.asarray(z, dtype=float).T)  # (k, R)
        R, n = X.shape[1:]
        M = self._cells[: self._scored].take(lt, axis=1).reshape(d, d + k + 1, R, n)
        bandits = self._bandits[: k * k + k].take(lt, axis=1)
        A0inv, beta = bandits[: k * k].reshape(k, k, R), bandits[k * k :]
        # x^T A^-1 (A^-1 symmetric), u = B^T A^-1 x and x . A^-1 b: (d + k + 1, R, n)
        # the products in the gathered copy's own memory (nothing else reads it)
        xM = add(np.multiply(X[:, None], M, out=M), axis=0)
        Ax, u, mean = xM[:d], xM[d : d + k], xM[d + k]
        w = zT[:, :, None] - u
        wA = add(np.multiply(w[:, None], A0inv[:, :, :, None]), axis=0)  # (k, R, n)
        s = add(np.multiply(Ax, X, out=Ax), axis=0)  # Ax is not read again
        s += add(np.multiply(wA, w, out=wA), axis=0)
        np.maximum(s, 0.0, out=s)
        mean += add(zT * beta, axis=0)[:, None]
        mean -= add(np.multiply(u, beta[:, :, None], out=u), axis=0)
        s = np.sqrt(s, out=s)
        s *= self.alpha
        s += mean  # mean + alpha sqrt(s): the same sum
        return s

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        n, d, k, add = self.n, self.d, self.k, self._add
        lt = self._first_bandit + subtasks
        cell = lt * n + actors
        x, zr, cells, bandits = self._x, self._zr, self._u_cells, self._u_bandits
        np.copyto(self._x_in, np.asarray(contexts)[self.rr, actors])  # x: (d, R)
        np.copyto(zr[:k], np.asarray(z).T)
        np.copyto(zr[k], rewards)  # [z; r] (k + 1, R)
        zT = zr[:k]
        all_cells = self._all_cells
        np.take(all_cells, cell, axis=1, out=cells)  # (rows, R), updated in place below
        np.take(self._bandits, lt, axis=1, out=bandits)
        M, Bb = self._cell_blocks(cells)
        Ainv, C = M[:, :d], M[:, d : d + k]
        A0inv, beta, A0b0 = self._bandit_blocks(bandits)
        # Algorithm 2, lines 17-22; [A0; b0] and [B | b] step together
        # (B^T A^-1 B with b^T A^-1 B, x z^T with x r)
        BC, BCsum = self._BC, self._BCsum
        A0b0 += add(np.multiply(Bb[:, :, None], C[:, None, :], out=BC), axis=0, out=BCsum)
        u = add(np.multiply(Ainv, x[None], out=self._dd), axis=1, out=self._u)
        xu = add(np.multiply(x, u, out=self._xu), axis=0, out=self._den)
        uu = np.multiply(u[:, None], u[None, :], out=self._dd)
        Ainv -= np.divide(uu, np.add(1.0, xu, out=xu), out=uu)
        Bb += np.multiply(x[:, None], zr[None], out=self._xzr)
        add(np.multiply(Ainv[:, :, None], Bb[None], out=self._ABb), axis=1, out=M[:, d:])
        zz = np.multiply(zr[:, None], zT[None], out=self._zz)  # [C | Ab] above
        zz -= add(np.multiply(Bb[:, :, None], C[:, None, :], out=BC), axis=0, out=BCsum)
        A0b0 += zz
        all_cells[:, cell] = cells
        if k:
            _sym_inverse(A0b0[:k], out=A0inv)
            add(np.multiply(A0inv, A0b0[k][None], out=self._kk), axis=1, out=beta)
        self._bandits[:, lt] = bandits


@register("linucb_discounted")
class LinUCBDiscounted(OneLane, LearningSelector):
    """Discounted LinUCB (D-LinUCB, Russac et al. 2019), one model per actor and subtask.

    For drifting actors: observations are down-weighted by ``gamma`` per decision.
    Per actor a of a subtask bandit, after t decisions of that bandit,
    ``V = lambda_ I + sum_s gamma^(t-s) x_s x_s^T``,
    ``V~ = lambda_ I + sum_s gamma^(2(t-s)) x_s x_s^T``, ``b = sum_s gamma^(t-s) r_s x_s``
    (sums over the decisions s that chose a), which is the paper's recursion
    ``V <- gamma V + x x^T + (1 - gamma) lambda_ I`` (likewise ``V~`` with gamma^2)
    applied at every decision of the bandit to every actor (time passes for all
    actors; only the chosen one gets the ``x x^T`` term). Score
    ``x . V^-1 b + alpha * sqrt(x^T V^-1 V~ V^-1 x)``; the constant ``alpha``
    stands in for the paper's theoretical radius ``beta_t``, as LinUCB's alpha does.
    Features: ``request.contexts[a]`` plus a constant 1 if ``intercept``.

    Numerics: the decayed sums are stored rescaled by gamma^-t (rebased before they
    could overflow), with an eigendecomposition of each actor's ``V - lambda_ I``,
    so that the decay of all actors costs nothing and ``V^-1`` is exact for any t;
    only the chosen actor's decomposition is recomputed (d x d) on update.

    Parameters:
        gamma: discount factor per decision of the subtask bandit, in (0, 1], default 0.99.
        lambda_: ridge regularisation, default 1.0.
        alpha: width of the confidence bound (exploration), default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self,
        gamma: float = 0.99,
        lambda_: float = 1.0,
        alpha: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
    ):
        self.gamma = gamma
        self.lambda_ = lambda_
        self.alpha = alpha
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> DiscountedLanes:
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        return DiscountedLanes(
            settings[0], len(settings), self.gamma, self.lambda_, self.alpha, self.intercept
        )


class DiscountedLanes:
    """R lanes of D-LinUCB; see :class:`LinUCBDiscounted` for the model and numerics."""

    # rebase the rescaled sums when gamma^t falls below this (gamma^2t stays > 1e-200)
    _REBASE = 1e-100

    def __init__(
        self, setting: Setting, R: int, gamma: float, lam: float, alpha: float, intercept: bool
    ):
        S, n = setting.n_subtasks, setting.n_actors
        d = len(setting.actor_features) + bool(intercept)
        self.gamma, self.lam, self.alpha, self.intercept = gamma, lam, alpha, intercept
        self.rr = np.arange(R)
        self.scale = np.ones((R, S))  # gamma^t since the last rebase, per lane and bandit
        self.Mu = np.zeros((R, S, n, d, d))  # (V - lambda I) / scale
        self.Mtu = np.zeros((R, S, n, d, d))  # (V~ - lambda I) / scale^2
        self.bu = np.zeros((R, S, n, d))  # b / scale
        # eigendecomposition of Mu = Q diag(e) Q^T, and Mtu, bu in that basis
        self.Q = np.broadcast_to(np.eye(d), (R, S, n, d, d)).copy()
        self.e = np.zeros((R, S, n, d))
        self.Pt = np.zeros((R, S, n, d, d))  # Q^T Mtu Q
        self.qb = np.zeros((R, S, n, d))  # Q^T bu
        self.last_scores = np.zeros((R, n))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        rr, j = self.rr, subtasks
        X = with_intercept(contexts, self.intercept)
        scale = self.scale[rr, j][:, None]  # (R, 1)
        c = (X[..., :, None] * self.Q[rr, j]).sum(axis=-2)  # Q^T x, (R, n, d)
        g = c / (scale[..., None] * self.e[rr, j] + self.lam)  # Q^T V^-1 x
        mean = scale * (g * self.qb[rr, j]).sum(axis=-1)
        Pg = (self.Pt[rr, j] * g[..., None, :]).sum(axis=-1)
        width2 = self.lam * (g * g).sum(axis=-1) + scale * scale * (g * Pg).sum(axis=-1)
        self.last_scores = mean + self.alpha * np.sqrt(np.maximum(width2, 0.0))
        return masked_argmax(self.last_scores, available), np.ones(len(X))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        rr, j, a = self.rr, subtasks, actors
        x = with_intercept(contexts[rr, a], self.intercept)  # (R, d)
        self.scale[rr, j] *= self.gamma
        for r in np.flatnonzero(self.scale[rr, j] < self._REBASE):
            jr = j[r]
            f = self.scale[r, jr]
            self.Mu[r, jr] *= f
            self.Mtu[r, jr] *= f * f
            self.bu[r, jr] *= f
            self.e[r, jr] *= f
            self.Pt[r, jr] *= f * f
            self.qb[r, jr] *= f
            self.scale[r, jr] = 1.0
        s = self.scale[rr, j]
        xx = x[:, :, None] * x[:, None, :]
        Mu = self.Mu[rr, j, a] + xx / s[:, None, None]
        Mtu = self.Mtu[rr, j, a] + xx / (s * s)[:, None, None]
        bu = self.bu[rr, j, a] + (np.asarray(rewards, dtype=float) / s)[:, None] * x
        e, Q = np.linalg.eigh(Mu)  # one LAPACK call per matrix: lanes stay independent
        MtQ = (Mtu[..., :, :, None] * Q[..., None, :, :]).sum(axis=-2)
        self.Mu[rr, j, a], self.Mtu[rr, j, a], self.bu[rr, j, a] = Mu, Mtu, bu
        self.e[rr, j, a] = np.maximum(e, 0.0)  # Mu is PSD; clip rounding
        self.Q[rr, j, a] = Q
        self.Pt[rr, j, a] = (Q[..., :, :, None] * MtQ[..., :, None, :]).sum(axis=-3)
        self.qb[rr, j, a] = (Q * bu[..., :, None]).sum(axis=-2)
