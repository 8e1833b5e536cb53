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

from policies.base import Decision, Request, Setting, choose_among
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept


def _spd_inverse(A: np.ndarray, out: np.ndarray) -> None:
    """Write the inverse of the small symmetric positive definite ``A`` (A0) to ``out``.

    ``A`` is symmetrised first (``B^T C`` is symmetric only up to rounding). Closed
    form for k <= 2, the usual case, where numpy's solve costs more in call
    overhead than in arithmetic; a linear solve otherwise.
    """
    k = A.shape[0]
    if k == 1:
        out[0, 0] = 1.0 / A[0, 0]
    elif k == 2:
        (a, b), (c, d) = A.tolist()
        b = 0.5 * (b + c)
        A[0, 1] = A[1, 0] = b
        det = a * d - b * b
        out[0, 0], out[0, 1], out[1, 0], out[1, 1] = d / det, -b / det, -b / det, a / det
    else:
        A[...] = 0.5 * (A + A.T)
        out[...] = np.linalg.solve(A, np.eye(k))


class RidgeArms:
    """Per-arm ridge regressions, one set per subtask type (the disjoint model).

    For bandit ``j`` and arm ``a``: ``A = lam * I + sum x x^T``, ``b = sum r x``,
    ``theta = A^-1 b``. ``Ainv`` is maintained by Sherman-Morrison updates.
    ``Ainv`` and ``theta`` are views into one array ``[A^-1 | theta]`` of shape
    ``(n_subtasks, n_actors, d, d + 1)`` so that one batched product ``x^T [A^-1 | theta]``
    yields both the variance and the mean term of every arm.
    """

    def __init__(self, n_subtasks: int, n_actors: int, d: int, lam: float) -> None:
        self.d = d
        self.G = np.zeros((n_subtasks, n_actors, d, d + 1))
        self.Ainv = self.G[..., :d]
        self.Ainv[...] = np.eye(d) / lam
        self.theta = self.G[..., d]
        self.b = np.zeros((n_subtasks, n_actors, d))

    def mean_and_variance(self, subtask: int, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``x_a . theta_a`` and ``x_a^T A_a^-1 x_a`` for every arm (rows of ``X``)."""
        r = np.matmul(X[:, None, :], self.G[subtask])[:, 0, :]
        var = (r[:, : self.d] * X).sum(axis=1)
        # Ainv is positive definite; a negative value is rounding only
        np.maximum(var, 0.0, out=var)
        return r[:, self.d], var

    def update(self, subtask: int, actor: int, x: np.ndarray, reward: float) -> None:
        Ainv = self.Ainv[subtask, actor]
        u = Ainv @ x
        # u u^T is exactly symmetric, so Ainv stays exactly symmetric
        Ainv -= (u[:, None] * u) / (1.0 + x @ u)
        b = self.b[subtask, actor]
        b += reward * x
        self.theta[subtask, actor] = Ainv @ b


@register("linucb_disjoint")
class LinUCBDisjoint(LearningSelector):
    """Disjoint LinUCB (Li et al. 2010, Algorithm 1): one ridge model per actor and subtask.

    The features of actor a are its context row ``request.contexts[a]`` only (the
    shared context ``z`` is not used: it is the same for every actor, so it cannot
    change which actor is best under a per-actor model without interactions), plus
    a constant 1 if ``intercept``. Ridge identity prior (``A_a = I``, ``b_a = 0``).
    Score ``x . theta_a + alpha * sqrt(x^T A_a^-1 x)``.

    Parameters:
        alpha: width of the confidence bound (exploration), default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(self, alpha: float = 1.0, intercept: bool = False, prior: PriorSpec = None):
        self.alpha = alpha
        self.intercept = intercept
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        d = len(setting.actor_features) + bool(self.intercept)
        self.model = RidgeArms(setting.n_subtasks, setting.n_actors, d, 1.0)
        self.last_scores = np.zeros(setting.n_actors)
        self._warm_start()

    def select(self, request: Request) -> Decision:
        X = with_intercept(request.contexts, self.intercept)
        mean, var = self.model.mean_and_variance(request.subtask, X)
        self.last_scores = mean + self.alpha * np.sqrt(var, out=var)
        return Decision(choose_among(self.last_scores, request.available), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        x = with_intercept(request.contexts[decision.actor], self.intercept)
        self.model.update(request.subtask, decision.actor, x, float(reward))


@register("linucb_hybrid")
class LinUCBHybrid(LearningSelector):
    """Hybrid LinUCB (Li et al. 2010, Algorithm 2): shared beta on z plus theta per actor.

    Model ``E[r] = z . beta + x_a . theta_a`` with shared features ``z = request.z``
    (the same for every actor) and per-actor features ``x_a = request.contexts[a]``
    (plus a constant 1 if ``intercept``), one independent bandit per subtask type,
    ridge identity prior (``A0 = I_k``, ``A_a = I_d``, ``B_a = 0``). Score as in the
    paper, ``z.beta + x.theta_a + alpha * sqrt(s_a)``; the variance term ``s_a`` is
    evaluated as ``(z - u)^T A0^-1 (z - u) + x^T A_a^-1 x`` with
    ``u = B_a^T A_a^-1 x``, which is the paper's four-term expression regrouped.
    ``A_a^-1`` is updated by Sherman-Morrison; ``A0`` (k x k, not a rank-one
    update) is re-solved once per update, never per decision. After ``select`` the
    scores of all actors are in ``last_scores``.

    Parameters:
        alpha: width of the confidence bound (exploration), default 1.0.
        intercept: append a constant 1 to the per-actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(self, alpha: float = 1.0, intercept: bool = False, prior: PriorSpec = None):
        self.alpha = alpha
        self.intercept = intercept
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        S, n = setting.n_subtasks, setting.n_actors
        k = len(setting.shared_features)
        d = len(setting.actor_features) + bool(self.intercept)
        self.k, self.d = k, d
        self.A0 = np.broadcast_to(np.eye(k), (S, k, k)).copy()
        self.A0inv = self.A0.copy()
        self.b0 = np.zeros((S, k))
        self.beta = np.zeros((S, k))
        # [A_a^-1 | A_a^-1 B_a] in one array: one batched product x^T G gives both
        # A_a^-1 x (A_a^-1 is symmetric) and u = B_a^T A_a^-1 x
        self.G = np.zeros((S, n, d, d + k))
        self.Ainv = self.G[..., :d]
        self.Ainv[...] = np.eye(d)
        self.C = self.G[..., d:]  # A_a^-1 B_a, refreshed for the arm an update touches
        self.B = np.zeros((S, n, d, k))
        self.b = np.zeros((S, n, d))
        self.Ab = np.zeros((S, n, d))  # A_a^-1 b_a
        self.last_scores = np.zeros(n)
        self._warm_start()

    def scores(self, request: Request) -> np.ndarray:
        """The upper confidence bound of every actor for ``request``."""
        j, d = request.subtask, self.d
        z = np.asarray(request.z, dtype=float)
        X = with_intercept(request.contexts, self.intercept)
        beta = self.beta[j]
        R = np.matmul(X[:, None, :], self.G[j])[:, 0, :]  # [(A^-1 x)^T | u^T], (n, d + k)
        u = R[:, d:]
        w = z - u
        s = (R[:, :d] * X).sum(axis=1)
        s += ((w @ self.A0inv[j]) * w).sum(axis=1)
        np.maximum(s, 0.0, out=s)  # a sum of positive definite forms: clip rounding
        # x . theta_a = x . A_a^-1 b_a - u . beta, with theta_a = A_a^-1 (b_a - B_a beta)
        mean = (X * self.Ab[j]).sum(axis=1)
        mean += z @ beta
        mean -= u @ beta
        return mean + self.alpha * np.sqrt(s, out=s)

    def select(self, request: Request) -> Decision:
        self.last_scores = self.scores(request)
        return Decision(choose_among(self.last_scores, request.available), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        j, a, r = request.subtask, decision.actor, float(reward)
        z = np.asarray(request.z, dtype=float)
        x = with_intercept(request.contexts[a], self.intercept)
        A0, b0 = self.A0[j], self.b0[j]
        Ainv, B, b = self.Ainv[j, a], self.B[j, a], self.b[j, a]
        # Algorithm 2, lines 17-22
        A0 += B.T @ self.C[j, a]
        b0 += self.C[j, a].T @ b
        u = Ainv @ x
        Ainv -= (u[:, None] * u) / (1.0 + x @ u)
        B += x[:, None] * z
        b += r * x
        C = Ainv @ B
        self.C[j, a] = C
        self.Ab[j, a] = Ainv @ b
        A0 += z[:, None] * z - B.T @ C
        b0 += r * z - C.T @ b
        if self.k:
            _spd_inverse(A0, self.A0inv[j])
            self.beta[j] = self.A0inv[j] @ b0


@register("linucb_discounted")
class LinUCBDiscounted(LearningSelector):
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

    # rebase the rescaled sums when gamma^t falls below this (gamma^2t stays > 1e-200)
    _REBASE = 1e-100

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

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        if not 0.0 < self.gamma <= 1.0:
            raise ValueError(f"gamma must be in (0, 1], got {self.gamma}")
        S, n = setting.n_subtasks, setting.n_actors
        d = len(setting.actor_features) + bool(self.intercept)
        self.scale = np.ones(S)  # gamma^t since the last rebase, per bandit
        self.Mu = np.zeros((S, n, d, d))  # (V - lambda I) / scale
        self.Mtu = np.zeros((S, n, d, d))  # (V~ - lambda I) / scale^2
        self.bu = np.zeros((S, n, d))  # b / scale
        # eigendecomposition of Mu = Q diag(e) Q^T, and Mtu, bu in that basis
        self.Q = np.broadcast_to(np.eye(d), (S, n, d, d)).copy()
        self.e = np.zeros((S, n, d))
        self.Pt = np.zeros((S, n, d, d))  # Q^T Mtu Q
        self.qb = np.zeros((S, n, d))  # Q^T bu
        self.last_scores = np.zeros(n)
        self._warm_start()

    def scores(self, request: Request) -> np.ndarray:
        """The upper confidence bound of every actor for ``request``."""
        j = request.subtask
        X = with_intercept(request.contexts, self.intercept)
        scale = self.scale[j]
        c = np.matmul(X[:, None, :], self.Q[j])[:, 0, :]  # Q^T x, (n, d)
        g = c / (scale * self.e[j] + self.lambda_)  # Q^T V^-1 x
        mean = scale * np.einsum("nd,nd->n", g, self.qb[j])
        Pg = np.matmul(self.Pt[j], g[:, :, None])[:, :, 0]
        width2 = self.lambda_ * np.einsum("nd,nd->n", g, g)
        width2 += scale * scale * np.einsum("nd,nd->n", g, Pg)
        return mean + self.alpha * np.sqrt(np.maximum(width2, 0.0))

    def select(self, request: Request) -> Decision:
        self.last_scores = self.scores(request)
        return Decision(choose_among(self.last_scores, request.available), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        j, a = request.subtask, decision.actor
        x = with_intercept(request.contexts[a], self.intercept)
        self.scale[j] *= self.gamma
        if self.scale[j] < self._REBASE:
            s = self.scale[j]
            self.Mu[j] *= s
            self.Mtu[j] *= s * s
            self.bu[j] *= s
            self.e[j] *= s
            self.Pt[j] *= s * s
            self.qb[j] *= s
            self.scale[j] = 1.0
        s = self.scale[j]
        xx = np.outer(x, x)
        self.Mu[j, a] += xx / s
        self.Mtu[j, a] += xx / (s * s)
        self.bu[j, a] += (float(reward) / s) * x
        e, Q = np.linalg.eigh(self.Mu[j, a])
        self.e[j, a] = np.maximum(e, 0.0)  # Mu is PSD; clip rounding
        self.Q[j, a] = Q
        self.Pt[j, a] = Q.T @ self.Mtu[j, a] @ Q
        self.qb[j, a] = Q.T @ self.bu[j, a]
