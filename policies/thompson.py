"""Linear Thompson sampling (Agrawal and Goyal 2013), one ridge model per actor."""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from policies.base import Setting
from policies.lanes import OneLane
from policies.linucb import RidgeLanes, masked_argmax
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept

#: breakpoints of the composite rule (see choice_probabilities), in standard deviations
#: from a score's mean: for a narrow rival's step, and finer for the chosen score itself
_OFFSETS = np.array([-8.5, -4.0, -2.0, 0.0, 2.0, 4.0, 8.5])
_OWN_OFFSETS = np.array([-8.5, -6.0, -4.0, -3.0, -2.0, -1.0, 0.0, 1.0, 2.0, 3.0, 4.0, 6.0, 8.5])
#: a rival at least this fraction as wide as the chosen score is smooth on its pieces
_NARROW = 0.35
#: beyond this many standard deviations a normal's density and tails are < 1e-16
_REACH = 8.5
#: Gauss-Legendre rule on each piece
_GL_NODES, _GL_WEIGHTS = np.polynomial.legendre.leggauss(10)
_INV_SQRT_2PI = 1.0 / np.sqrt(2.0 * np.pi)


def choice_probabilities(
    mean: np.ndarray, sd: np.ndarray, available: np.ndarray, actors: np.ndarray
) -> np.ndarray:
    """Per lane r, P(``actors[r]`` has the largest score) for independent normal scores.

    Lane r's scores are ``N(mean[r, a], sd[r, a]^2)`` (shapes ``(R, n)``); only the
    actors with ``available[r, a]`` compete. Deterministic scores (``sd = 0``) tie
    towards the lower index, as :func:`policies.linucb.masked_argmax` does. For a
    chosen actor c with ``sd_c > 0`` the probability is

        int phi((x - m_c) / s_c) / s_c * prod_{j != c} Phi((x - m_j) / s_j) dx

    over ``x`` above the best deterministic competitor, truncated to
    ``m_c +- 8.5 s_c`` (the density beyond is below 1e-16). The integrand is smooth
    except near each competitor's mean, where its factor steps from 0 to 1 over a
    few of *its* standard deviations, however narrow next to ``s_c``. So the interval
    is cut at ``m_c + s_c * _OWN_OFFSETS`` (pieces of at most one ``s_c`` where the
    density is not negligible) and, for each competitor j narrower than
    ``0.35 s_c``, at ``m_j + s_j * _OFFSETS`` (its step gets pieces of two ``s_j``);
    a wider competitor is smooth on the pieces already there. Each piece gets a
    10-point Gauss-Legendre rule. Against a 20-digit reference (sd ratios up to
    1000, 2 to 20 actors) the error is below 1e-10; the old 64-point Gauss-Hermite
    rule was off by up to 0.07 when a wide score competed with a narrow one. With
    ``sd_c = 0`` the probability is the product of ``Phi((m_c - m_j) / s_j)``, times 0
    if a deterministic competitor beats c.

    Lanes are independent to the last bit: each lane's arithmetic is element-wise and
    each lane's pieces are summed on their own. The result is clipped to
    ``[tiny, 1]`` so that a logged probability is always positive.
    """
    mean = np.asarray(mean, dtype=float)
    sd = np.asarray(sd, dtype=float)
    R, n = mean.shape
    rr = np.arange(R)
    actors = np.asarray(actors, dtype=np.int64)
    m_c, s_c = mean[rr, actors], sd[rr, actors]
    rival = np.array(available, dtype=bool, copy=True)
    rival[rr, actors] = False
    random = rival & (sd > 0)
    fixed = rival & (sd == 0)
    best_fixed = np.where(fixed, mean, -np.inf).max(axis=1)
    # a NaN sd is neither case below: its lane stays NaN, which the engines refuse
    out = np.full(R, np.nan)

    point = np.flatnonzero(s_c == 0)
    if point.size:
        mc = m_c[point][:, None]
        later = np.arange(n) > actors[point][:, None]
        beaten = (mc > mean[point]) | ((mc == mean[point]) & later)
        p = np.where(np.where(fixed[point], beaten, True).all(axis=1), 1.0, 0.0)
        rnd, s_safe = random[point], np.where(random[point], sd[point], 1.0)
        cdf = ndtr((mc - mean[point]) / s_safe)
        for j in range(n):
            p *= np.where(rnd[:, j], cdf[:, j], 1.0)
        out[point] = p

    live = np.flatnonzero(s_c > 0)
    if live.size:
        out[live] = _integrate(
            mean[live], sd[live], random[live], m_c[live], s_c[live], best_fixed[live]
        )
    return np.clip(out, np.finfo(float).tiny, 1.0)


def _integrate(M, S, rivals, m_c, s_c, best_fixed) -> np.ndarray:
    """The integral of :func:`choice_probabilities` for lanes whose chosen score is random."""
    L, n = M.shape
    lo = np.maximum(m_c - _REACH * s_c, best_fixed)
    hi = np.maximum(m_c + _REACH * s_c, lo)
    # a rival whose whole window lies below lo is Phi = 1.0 exactly over [lo, hi]
    rivals = rivals & (lo[:, None] < M + _REACH * S)
    # only a narrow rival's step needs pieces of its own
    narrow = rivals & (_NARROW * s_c[:, None] > S)
    cuts = np.where(narrow[:, :, None], M[:, :, None] + S[:, :, None] * _OFFSETS, lo[:, None, None])
    own = m_c[:, None] + s_c[:, None] * _OWN_OFFSETS
    cuts = np.concatenate([cuts.reshape(L, -1), own, lo[:, None], hi[:, None]], axis=1)
    np.clip(cuts, lo[:, None], hi[:, None], out=cuts)
    cuts.sort(axis=1)
    a, b = cuts[:, :-1], cuts[:, 1:]
    # the pieces of every lane in one flat array, lane by lane, without zero-length
    # ones: work in proportion to each lane's own pieces, not to the widest lane's
    lane, _ = np.nonzero(b > a)
    a, b = a[b > a], b[b > a]
    half, mid = 0.5 * (b - a), 0.5 * (a + b)
    x = mid + half * _GL_NODES[:, None]  # (nodes, pieces)
    s = s_c[lane]
    u = (x - m_c[lane]) / s
    f = np.exp(-0.5 * u * u) * (_INV_SQRT_2PI / s)
    # every rival at once (few numpy calls: the scalar policy is one lane); a lane's
    # non-rival gets mean -inf, so its factor is Phi(+inf) = 1.0 exactly
    used = np.flatnonzero(rivals.any(axis=0))
    if used.size:
        Mr = np.where(rivals[:, used], M[:, used], -np.inf)[lane].T  # (used, pieces)
        Sr = np.where(rivals[:, used], S[:, used], 1.0)[lane].T
        cdf = ndtr((x[None] - Mr[:, None]) / Sr[:, None])  # (used, nodes, pieces)
        # multiplied in rival order, element-wise: np.prod may reorder a short axis
        for factor in cdf:
            f *= factor
    # nodes added in order, element by element (sum() pairs a short axis differently)
    f *= _GL_WEIGHTS[:, None]
    piece = f[0].copy()
    for row in f[1:]:
        piece += row
    piece *= half
    # each lane's pieces are summed by themselves (a reduce per slice), so a lane's
    # result is the same bits whatever the other lanes are
    out = np.zeros(L)
    counts = np.bincount(lane, minlength=L)
    some = counts > 0
    if some.any():
        starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
        out[some] = np.add.reduceat(piece, starts[some])
    return out


def argmax_probability(
    mean: np.ndarray, sd: np.ndarray, actor: int, available: np.ndarray
) -> float:
    """P(actor has the largest score) for one request: :func:`choice_probabilities`, one lane."""
    p = choice_probabilities(
        np.asarray(mean, dtype=float)[None],
        np.asarray(sd, dtype=float)[None],
        np.asarray(available, dtype=bool)[None],
        np.array([actor]),
    )
    return float(p[0])


@register("lints")
class LinearThompson(OneLane, LearningSelector):
    """Linear Thompson sampling (Agrawal and Goyal 2013) with one ridge model per actor.

    Model, per subtask type and actor a: ``r = x . theta_a + noise`` with features
    ``x = request.contexts[a]`` (plus a constant 1 if ``intercept``). With
    ``B_a = lambda_ I + sum x x^T`` and ``f_a = sum r x``, the sampling distribution is
    ``theta_a ~ N(B_a^-1 f_a, v^2 B_a^-1)`` as in Agrawal and Goyal (lambda_ = 1; it is
    the Bayesian posterior under the prior ``theta_a ~ N(0, v^2 / lambda_ I)`` and Gaussian
    noise of variance ``v^2``). Each request draws one score per actor; since the
    score ``x_a . theta_a`` of independent per-actor posteriors is itself
    ``N(x_a . theta_hat_a, v^2 x_a^T B_a^-1 x_a)``, the score is sampled directly
    (one normal per actor from ``self.rng``), which has exactly the law of
    sampling theta_a first. The best available score wins.

    ``Decision.probability`` is the probability that this actor's score is the
    largest among the available actors, computed by deterministic numerical
    integration accurate to about 1e-11 (see :func:`choice_probabilities`), not by
    extra Monte Carlo draws: it uses no random numbers.

    Parameters:
        v: posterior scale (the v of Agrawal and Goyal; larger explores more), default 0.5.
        lambda_: ridge regularisation (``B_a`` starts at ``lambda_ I``), default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self,
        v: float = 0.5,
        intercept: bool = False,
        prior: PriorSpec = None,
        lambda_: float = 1.0,
    ):
        self.v = v
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> ThompsonLanes:
        return ThompsonLanes(settings[0], rngs, self.v, self.intercept, float(self.lambda_))


class ThompsonLanes:
    def __init__(
        self,
        setting: Setting,
        rngs: list[np.random.Generator],
        v: float,
        intercept: bool,
        lam: float = 1.0,
    ):
        d = len(setting.actor_features) + bool(intercept)
        R = len(rngs)
        self.model = RidgeLanes(R, setting.n_subtasks, setting.n_actors, d, lam)
        self.rngs, self.v, self.intercept = rngs, v, intercept
        self.last_scores = np.zeros((R, setting.n_actors))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        X = with_intercept(contexts, self.intercept)
        mean, var = self.model.mean_and_variance(subtasks, X)
        sd = self.v * np.sqrt(var)
        R, n = mean.shape
        noise = np.stack([rng.standard_normal(n) for rng in self.rngs])
        self.last_scores = mean + sd * noise
        actors = masked_argmax(self.last_scores, available)
        mask = np.ones((R, n), dtype=bool) if available is None else available
        return actors, choice_probabilities(mean, sd, mask, actors)

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        x = with_intercept(contexts[self.model.rr, actors], self.intercept)
        self.model.update(subtasks, actors, x, rewards)
