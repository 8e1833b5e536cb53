"""Per-decision off-policy estimators: DM, IPS, SNIPS, clipped IPS and DR.

Arrays come with a leading run axis: ``(R, E)`` for R runs of E logged events each,
``(R, E, A)`` for one value per actor. Runs are the independent unit (the events
of a run share one world, one proficiency path and one learning history), so every
estimator is written as a ratio of per-run sums, ``V = sum_r num_r / sum_r den_r``,
and its 95% interval is a percentile bootstrap that resamples whole runs.

With ``w_i = pi(a_i | x_i) / mu_i`` (target over logged propensity) and ``q(x, a)``
a reward model:

    DM          mean_i sum_a pi(a | x_i) q(x_i, a)
    IPS         mean_i w_i y_i
    SNIPS       sum_i w_i y_i / sum_i w_i
    clipped IPS mean_i min(w_i, M) y_i
    DR          mean_i [ sum_a pi(a | x_i) q(x_i, a) + w_i (y_i - q(x_i, a_i)) ]

Effective sample size (Kish): ``(sum w)^2 / sum w^2`` of the weights an estimator
uses (all n for DM, which does not reweight).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: the estimators, in the order reports list them
ESTIMATORS = ("DM", "IPS", "SNIPS", "clipped_IPS", "DR")
#: default weight clip of clipped IPS
CLIP = 10.0
#: bootstrap resamples of runs
BOOTSTRAP = 1000


@dataclass(frozen=True)
class Estimate:
    """One estimator's value with its bootstrap interval and effective sample size."""

    name: str
    value: float
    lo: float
    hi: float
    ess: float
    n: int

    def covers(self, truth: float) -> bool:
        return bool(self.lo <= truth <= self.hi)


def importance_weights(target: np.ndarray, action: np.ndarray, pscore: np.ndarray) -> np.ndarray:
    """``pi(a_i | x_i) / mu_i`` ``(R, E)`` from the target's probabilities ``(R, E, A)``."""
    pi_a = np.take_along_axis(target, action[..., None], axis=-1)[..., 0]
    return pi_a / pscore


def kish_ess(weights: np.ndarray) -> float:
    """``(sum w)^2 / sum w^2``; 0 when every weight is 0.

    Computed on ``w / max w`` (the ratio does not change): the squares of weights
    beyond 1e154 would overflow.
    """
    w = np.abs(np.asarray(weights, dtype=float).ravel())
    top = float(w.max()) if w.size else 0.0
    if top == 0.0:
        return 0.0
    w = w / top
    return float(w.sum()) ** 2 / float(np.dot(w, w))


def overflowing_weight(weights: np.ndarray) -> tuple[int, ...] | None:
    """The index of the largest weight if the estimators' sums could overflow, else None.

    Every estimator sums ``w_i y_i`` (|y| <= ~1e6) and the ESS sums squares: a weight
    above ``sqrt(float max / n)`` (about 1e150 for a million events) can make a
    sum infinite. Such a weight means a logged propensity near 0 (``1e-300``), a
    log no estimator can reweight.
    """
    w = np.asarray(weights, dtype=float)
    if w.size == 0:
        return None
    limit = np.sqrt(np.finfo(float).max / w.size) / 1e6
    finite = np.isfinite(w)
    if finite.all() and float(np.abs(w).max()) <= limit:
        return None
    flat = int(np.argmax(np.where(finite, np.abs(w), np.inf)))
    return tuple(int(i) for i in np.unravel_index(flat, w.shape))


def run_sums(
    y: np.ndarray,
    action: np.ndarray,
    pscore: np.ndarray,
    target: np.ndarray,
    q: np.ndarray | None,
    clip: float = CLIP,
) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per estimator: per-run numerators and denominators ``(R,)`` and its weights.

    ``y`` ``(R, E)`` the logged outcome, ``action`` ``(R, E)`` the logged actor,
    ``pscore`` its logged propensity, ``target`` ``(R, E, A)`` the target's
    probabilities, ``q`` ``(R, E, A)`` the reward model's predictions (None: no DM
    or DR).
    """
    R, E = y.shape
    w = importance_weights(target, action, pscore)
    count = np.full(R, float(E))
    ones = np.ones_like(w)
    out = {
        "IPS": ((w * y).sum(axis=1), count, w),
        "SNIPS": ((w * y).sum(axis=1), w.sum(axis=1), w),
        "clipped_IPS": ((np.minimum(w, clip) * y).sum(axis=1), count, np.minimum(w, clip)),
    }
    if q is not None:
        direct = (target * q).sum(axis=-1)
        q_a = np.take_along_axis(q, action[..., None], axis=-1)[..., 0]
        out["DM"] = (direct.sum(axis=1), count, ones)
        out["DR"] = ((direct + w * (y - q_a)).sum(axis=1), count, w)
    return {name: out[name] for name in ESTIMATORS if name in out}


def bootstrap_interval(
    num: np.ndarray,
    den: np.ndarray,
    rng: np.random.Generator,
    resamples: int = BOOTSTRAP,
    level: float = 0.95,
) -> tuple[float, float]:
    """Percentile interval of ``sum num / sum den`` over runs resampled with replacement.

    One run gives no interval (``(nan, nan)``): a single world says nothing about
    how much the estimate varies from world to world.
    """
    R = len(num)
    if R < 2:
        return float("nan"), float("nan")
    counts = rng.multinomial(R, np.full(R, 1.0 / R), size=resamples).astype(float)
    with np.errstate(invalid="ignore", divide="ignore"):
        values = (counts @ num) / (counts @ den)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return float("nan"), float("nan")
    tail = 100 * (1 - level) / 2
    lo, hi = np.percentile(values, [tail, 100 - tail])
    return float(lo), float(hi)


def estimate(
    y: np.ndarray,
    action: np.ndarray,
    pscore: np.ndarray,
    target: np.ndarray,
    q: np.ndarray | None = None,
    clip: float = CLIP,
    seed: int = 0,
    resamples: int = BOOTSTRAP,
) -> dict[str, Estimate]:
    """Every estimator's value, 95% interval (bootstrap over runs) and ESS."""
    rng = np.random.default_rng(seed)
    out = {}
    for name, (num, den, weights) in run_sums(y, action, pscore, target, q, clip).items():
        total = den.sum()
        value = float(num.sum() / total) if total > 0 else float("nan")
        lo, hi = bootstrap_interval(num, den, rng, resamples)
        out[name] = Estimate(name, value, lo, hi, kish_ess(weights), int(y.size))
    return out


def ridge_reward_model(
    features: np.ndarray,
    subtask: np.ndarray,
    action: np.ndarray,
    y: np.ndarray,
    n_subtasks: int,
    lam: float = 1.0,
) -> np.ndarray:
    """Predictions ``(R, E, A)`` of a ridge model fitted on the logged (context, actor) rows.

    One linear model per subtask type and actor on ``[1, features[..., a, :]]``
    (``features`` ``(R, E, A, f)``: what the policies see of every actor, shared
    context included), fitted on the rows where that actor was logged. An actor
    never logged for a type predicts 0 there.
    """
    R, E, A, f = features.shape
    phi = np.concatenate([np.ones((R, E, A, 1)), features], axis=-1).reshape(R * E, A, f + 1)
    j, a, yy = subtask.ravel(), action.ravel(), y.ravel()
    chosen = phi[np.arange(R * E), a]
    theta = np.zeros((n_subtasks, A, f + 1))
    eye = lam * np.eye(f + 1)
    for s in range(n_subtasks):
        for b in range(A):
            rows = (j == s) & (a == b)
            if rows.any():
                X = chosen[rows]
                theta[s, b] = np.linalg.solve(X.T @ X + eye, X.T @ yy[rows])
    q = (phi * theta[j]).sum(axis=-1)
    return q.reshape(R, E, A)
