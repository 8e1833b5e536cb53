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
from policies.hybrid_lanes import FeatureMajorHybridLanes, compiled_kernels, fits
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

    @staticmethod
    def prepare_process() -> None:
        """Load the compiled lane step (see :func:`policies.registry.prepare_process`)."""
        compiled_kernels()

    def lanes(
        self, settings: list[Setting], rngs: list[np.random.Generator]
    ) -> HybridLanes | FeatureMajorHybridLanes:
        s = settings[0]
        d, k = len(s.actor_features) + bool(self.intercept), len(s.shared_features)
        # the same bits either way; the feature-major layout is 2-3x faster (short sums only)
        lanes = FeatureMajorHybridLanes if fits(d, k) else HybridLanes
        return lanes(s, len(settings), self.alpha, self.intercept, float(self.lambda_))


def _sym_inverse(A: np.ndarray) -> np.ndarray:
    """Inverses of a stack of small symmetric positive definite matrices ``(..., k, k)``.

    ``A`` is symmetrised first (``B^T C`` is symmetric only up to rounding). Closed
    form for k <= 2 (the usual case), element-wise so that each matrix's result is
    independent of the stack; LAPACK (one matrix at a time) otherwise.
    """
    k = A.shape[-1]
    if k == 0:
        return A.copy()
    if k == 1:
        return 1.0 / A
    if k == 2:
        a, d = A[..., 0, 0], A[..., 1, 1]
        b = 0.5 * (A[..., 0, 1] + A[..., 1, 0])
        det = a * d - b * b
        out = np.empty_like(A)
        out[..., 0, 0] = d / det
        out[..., 0, 1] = out[..., 1, 0] = -b / det
        out[..., 1, 1] = a / det
        return out
    sym = 0.5 * (A + np.swapaxes(A, -1, -2))
    flat = sym.reshape(-1, k, k)
    eye = np.eye(k)
    return np.stack([np.linalg.solve(m, eye) for m in flat]).reshape(A.shape)


class HybridLanes(ArgmaxLanes):
    """R lanes of hybrid LinUCB, state with a leading lane axis.

    Shapes (R lanes, S subtask bandits, n actors, k shared and d actor features):
    ``A0``, ``A0inv`` (R, S, k, k); ``b0``, ``beta`` (R, S, k); ``Ainv`` (R, S, n, d, d);
    ``C = A_a^-1 B_a`` (R, S, n, d, k); ``B`` (R, S, n, d, k); ``b``, ``Ab = A_a^-1 b_a``
    (R, S, n, d). Products are element-wise multiplications summed along one axis.
    """

    def __init__(self, setting: Setting, R: int, alpha: float, intercept: bool, lam: float = 1.0):
        S, n = setting.n_subtasks, setting.n_actors
        k = len(setting.shared_features)
        d = len(setting.actor_features) + bool(intercept)
        self.k, self.d, self.alpha, self.intercept = k, d, alpha, intercept
        self.rr = np.arange(R)
        self.A0 = np.broadcast_to(np.eye(k) * lam, (R, S, k, k)).copy()
        self.A0inv = np.broadcast_to(np.eye(k) / lam, (R, S, k, k)).copy()
        self.b0 = np.zeros((R, S, k))
        self.beta = np.zeros((R, S, k))
        self.Ainv = np.broadcast_to(np.eye(d) / lam, (R, S, n, d, d)).copy()
        self.C = np.zeros((R, S, n, d, k))
        self.B = np.zeros((R, S, n, d, k))
        self.b = np.zeros((R, S, n, d))
        self.Ab = np.zeros((R, S, n, d))
        self.last_scores = np.zeros((R, n))

    def scores(self, subtasks: np.ndarray, z: np.ndarray, contexts: np.ndarray) -> np.ndarray:
        rr, j = self.rr, subtasks
        X = with_intercept(contexts, self.intercept)  # (R, n, d)
        Ainv = self.Ainv[rr, j]  # (R, n, d, d)
        C = self.C[rr, j]  # (R, n, d, k)
        beta = self.beta[rr, j]  # (R, k)
        Xc = X[..., :, None]
        Ax = (Xc * Ainv).sum(axis=-2)  # x^T A^-1 (A^-1 symmetric), (R, n, d)
        u = (Xc * C).sum(axis=-2)  # u = B^T A^-1 x, (R, n, k)
        w = z[:, None, :] - u
        wA = (w[..., :, None] * self.A0inv[rr, j][:, None]).sum(axis=-2)
        s = (Ax * X).sum(axis=-1) + (wA * w).sum(axis=-1)
        np.maximum(s, 0.0, out=s)  # a sum of positive definite forms: clip rounding
        # x . theta_a = x . A_a^-1 b_a - u . beta, with theta_a = A_a^-1 (b_a - B_a beta)
        mean = (X * self.Ab[rr, j]).sum(axis=-1)
        mean += (z * beta).sum(axis=-1)[:, None]
        mean -= (u * beta[:, None, :]).sum(axis=-1)
        return mean + self.alpha * np.sqrt(s, out=s)

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        rr, j, a = self.rr, subtasks, actors
        x = with_intercept(contexts[rr, a], self.intercept)  # (R, d)
        r = np.asarray(rewards, dtype=float)
        Ainv, B, b, C = self.Ainv[rr, j, a], self.B[rr, j, a], self.b[rr, j, a], self.C[rr, j, a]
        A0, b0 = self.A0[rr, j], self.b0[rr, j]
        # Algorithm 2, lines 17-22
        A0 += (B[..., :, :, None] * C[..., :, None, :]).sum(axis=-3)  # B^T A^-1 B
        b0 += (C * b[..., None]).sum(axis=-2)  # B^T A^-1 b
        u = (Ainv * x[:, None, :]).sum(axis=-1)
        xu = (x * u).sum(axis=-1)
        Ainv -= (u[:, :, None] * u[:, None, :]) / (1.0 + xu)[:, None, None]
        B += x[:, :, None] * z[:, None, :]
        b += r[:, None] * x
        C = (Ainv[..., :, :, None] * B[..., None, :, :]).sum(axis=-2)
        Ab = (Ainv * b[:, None, :]).sum(axis=-1)
        A0 += z[:, :, None] * z[:, None, :] - (B[..., :, :, None] * C[..., :, None, :]).sum(axis=-3)
        b0 += r[:, None] * z - (C * b[..., None]).sum(axis=-2)
        self.Ainv[rr, j, a], self.B[rr, j, a], self.b[rr, j, a] = Ainv, B, b
        self.C[rr, j, a], self.Ab[rr, j, a] = C, Ab
        self.A0[rr, j], self.b0[rr, j] = A0, b0
        if self.k:
            A0inv = _sym_inverse(A0)
            self.A0inv[rr, j] = A0inv
            self.beta[rr, j] = (A0inv * b0[:, None, :]).sum(axis=-1)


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
