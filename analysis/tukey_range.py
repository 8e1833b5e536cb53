"""The studentized range distribution (cdf, sf, quantile) by fixed-order Gauss-Legendre
quadrature, for Tukey HSD.

``scipy.stats.studentized_range`` runs an adaptive ``nquad`` per point (tens of ms
each, 0.3 s of CPU for one 4-policy Tukey table); here every point of an array is
integrated at once on the same fixed rules, in numpy.

With s = sqrt(chi2_df / df) the studentized range is W / s, W the range of k standard
normals, so

    P(Q > q) = E_s[ R(q s) ],  R(w) = P(W > w) = k int phi(z) (b^(k-1) - a^(k-1)) dz,

with b = P(Z > z) and a = P(z < Z < z + w). Both integrals are written without
cancellation: the outer one in t = log s, where the scale is a smooth bump (width about
1 / sqrt(2 df)) instead of a spike at s = 1 for the large df of a study; the inner one
as b^(k-1) (1 - (a / b)^(k-1)) through log1p/expm1, so that a p-value of 1e-30 keeps
its digits instead of being 1 - 0.999... as scipy's sf is.
"""

from __future__ import annotations

import math

import numpy as np
from scipy import special

# Mass of the scale's distribution left out on each side of the outer window.
_TAIL = 1e-18
# Half-width of the inner window around the centre -w/2 of the tail's integrand
# phi(z) P(Z > z + w), a Gaussian of sd 1/sqrt(2) there: erfc(8.5) ~ 1e-33 is left out.
_HALF = 8.5
# 16-point Gauss-Legendre panels. Their widths were tuned against a rule twice as fine
# with wider windows (k 2..20, df 3..inf, q 0.05..300): 4e-14 absolute, 5e-12 relative
# on the sf. In z: _Z_PANEL / sqrt(k) (the lower tail's integrand has sd ~1/sqrt(k)),
# at most _Z_PANEL_MAX (the upper tail's has sd 1/sqrt(2)); in t: _T_PANEL_SD sd of the
# scale's bump, at most _T_PANEL_MAX / sqrt(k) (log W turns over ~1/sqrt(k)).
_RULE = 16
_X, _W = special.roots_legendre(_RULE)
_Z_PANEL = 8.0
_Z_PANEL_MAX = 2.0
_T_PANEL_SD = 6.0
_T_PANEL_MAX = 1.5
# (q, t, z) points per block of work: bounds the temporaries to tens of MB
_BLOCK = 1_000_000


def _panels(lo: np.ndarray, hi: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights of ``count`` equal Gauss-Legendre panels on [lo, hi], per element
    of lo/hi (a new last axis of count * _RULE points)."""
    edges = np.linspace(0.0, 1.0, count + 1)
    half = (edges[1] - edges[0]) / 2
    unit = ((edges[:-1, None] + half) + half * _X[None, :]).ravel()
    weight = np.tile(half * _W, count)
    span = (hi - lo)[..., None]
    return lo[..., None] + span * unit, span * weight


def _z_panels(k: int) -> int:
    return math.ceil(2 * _HALF / min(_Z_PANEL_MAX, _Z_PANEL / math.sqrt(k)))


def _range_probs(w: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """P(W <= w) and P(W > w) for the range W of k standard normals, each integrated
    directly (no 1 - x) and the smaller of the two trusted."""
    centre = -w / 2
    # Above z_top the minimum of the k normals has mass < _TAIL: nothing left to count.
    z_top = -special.ndtri(_TAIL ** (1 / k))
    hi = np.minimum(centre + _HALF, z_top)
    lo = np.minimum(centre - _HALF, hi - 1.0)
    z, dz = _panels(lo, hi, _z_panels(k))
    wz = w[..., None]
    b = special.ndtr(-z)
    c = special.ndtr(-(z + wz))
    # a = P(z < Z < z + w), from the side where both terms are small
    a = np.where(z + wz / 2 < 0, special.ndtr(z + wz) - special.ndtr(z), b - c)
    dens = k * np.exp(-z * z / 2) / math.sqrt(2 * math.pi) * dz
    with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
        # b^(k-1) - a^(k-1) = -b^(k-1) expm1((k-1) log1p(-c/b)), with c = b - a
        ratio = np.where(b > 0, c / b, 1.0)
        upper = -(b ** (k - 1)) * np.expm1((k - 1) * np.log1p(-np.minimum(ratio, 1.0)))
        sf = np.sum(dens * np.where(b > 0, upper, 0.0), axis=-1)
        cdf = np.sum(dens * np.maximum(a, 0.0) ** (k - 1), axis=-1)
    trust_sf = sf < 0.5
    return np.where(trust_sf, 1 - sf, cdf), np.where(trust_sf, sf, 1 - cdf)


def _log_scale_window(df: float, q: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """Window in t = log s holding all but 2 _TAIL of the scale's mass, widened to
    where the integrands' own bumps move: left for the upper tail (its integrand is the
    scale's density times ~exp(-q^2 s^2 / 4), a chi of df + q^2/2 'degrees'), right for
    the lower tail (times ~s^(k-1) for small q)."""
    half_df = df / 2
    t_lo = 0.5 * math.log(special.gammaincinv(half_df, _TAIL) / half_df)
    t_hi = 0.5 * math.log(special.gammainccinv(half_df, _TAIL) / half_df)
    lo = t_lo + 0.5 * np.log(df / (df + q * q / 2))
    hi = t_hi + 0.5 * math.log((df + k - 1) / df)
    return lo, np.broadcast_to(hi, lo.shape)


def _cdf_sf(q: np.ndarray, k: int, df: float) -> tuple[np.ndarray, np.ndarray]:
    """cdf and sf at finite q > 0."""
    if math.isinf(df):
        return _range_probs(q, k)
    lo, hi = _log_scale_window(df, q, k)
    # A far upper tail widens its window: points are grouped by their number of panels.
    width = min(_T_PANEL_SD / math.sqrt(2 * df), _T_PANEL_MAX / math.sqrt(k))
    counts = np.maximum(2, np.ceil((hi - lo) / width)).astype(int)
    cdf, sf = np.empty(q.shape), np.empty(q.shape)
    for count in np.unique(counts):
        same = np.flatnonzero(counts == count)
        t, dt = _panels(lo[same], hi[same], int(count))
        # The scale's density in t, exp(df (t - s^2/2)) up to a constant, written about
        # its mode t = 0 (no cancellation of terms ~df); normalised on the nodes, so
        # that the rule's own error on the density cancels.
        weight = np.exp(-df * (0.5 * np.expm1(2 * t) - t)) * dt
        weight /= weight.sum(axis=-1, keepdims=True)
        scale = np.exp(t)
        step = max(1, _BLOCK // (t.shape[1] * _z_panels(k) * _RULE))
        for i in range(0, same.size, step):
            part = slice(i, i + step)
            inner_cdf, inner_sf = _range_probs(q[same[part], None] * scale[part], k)
            cdf[same[part]] = np.sum(weight[part] * inner_cdf, axis=-1)
            sf[same[part]] = np.sum(weight[part] * inner_sf, axis=-1)
    # each sum has its own rounding; the smaller one holds the digits
    upper = sf < 0.5
    return np.where(upper, 1 - sf, cdf), np.where(upper, sf, 1 - cdf)


def _check(k: int, df: float) -> None:
    if int(k) != k or k < 2:
        raise ValueError(f"studentized range: k must be an integer >= 2 (got {k})")
    if not df > 0:
        raise ValueError(f"studentized range: df must be > 0 (got {df})")


def _evaluate(q: np.ndarray | float, k: int, df: float) -> tuple[np.ndarray, np.ndarray]:
    _check(k, df)
    q = np.asarray(q, dtype=float)
    flat = q.ravel()
    cdf, sf = np.full(flat.shape, np.nan), np.full(flat.shape, np.nan)
    below = flat <= 0
    cdf[below], sf[below] = 0.0, 1.0
    top = np.isposinf(flat)
    cdf[top], sf[top] = 1.0, 0.0
    inside = np.isfinite(flat) & ~below
    if inside.any():
        cdf[inside], sf[inside] = _cdf_sf(flat[inside], int(k), float(df))
    return cdf.reshape(q.shape), sf.reshape(q.shape)


def cdf(q: np.ndarray | float, k: int, df: float) -> np.ndarray:
    """P(Q <= q) of the studentized range of k means with df degrees of freedom (df may
    be inf); NaN where q is NaN."""
    return _evaluate(q, k, df)[0]


def sf(q: np.ndarray | float, k: int, df: float) -> np.ndarray:
    """P(Q > q), the Tukey HSD p-value of a studentized difference q; NaN where q is NaN."""
    return _evaluate(q, k, df)[1]


def quantile(level: float, k: int, df: float) -> float:
    """The q with P(Q <= q) = level: Tukey's critical value at confidence ``level``."""
    _check(k, df)
    if not 0 < level < 1:
        raise ValueError(f"studentized range: level must be in (0, 1) (got {level})")
    # Solve on whichever tail is the smaller probability, where it has its digits.
    if level <= 0.5:

        def gap(x: float) -> float:
            return float(_evaluate(x, k, df)[0]) - level
    else:
        alpha = 1 - level

        def gap(x: float) -> float:
            return alpha - float(_evaluate(x, k, df)[1])

    top = 8.0
    while gap(top) < 0:
        top *= 2
    # imported here: the figure workers import this module (through the statistics)
    # but never solve for a quantile, and scipy.optimize costs them 0.2 s of CPU at start
    from scipy import optimize

    return float(optimize.brentq(gap, 0.0, top, xtol=1e-300, rtol=1e-14, maxiter=200))
