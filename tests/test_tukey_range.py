"""The studentized range of analysis.tukey_range against scipy.stats.studentized_range,
exact forms and published tables, and analysis.oneway.tukey against scipy.stats.tukey_hsd.

scipy's values come from an adaptive nquad with epsabs 1e-11 (its sf is 1 - cdf), so
against scipy the tolerances are 1e-9 absolute on cdf/sf and 1e-7 relative on the
quantile; the deep upper tail is checked against the exact k = 2 form instead, where
scipy's 1 - cdf has no digits left.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis import tukey_range
from analysis.oneway import TUKEY_COLUMNS, tukey

KS = [2, 3, 4, 5, 8, 11, 20]
DFS = [2, 3, 5, 10, 30, 120, 1000, 1996, 10000, math.inf]
QS = np.array([0.1, 0.5, 1.0, 2.0, 3.0, 4.0, 5.0, 6.5, 8.0, 10.0])
SF_ABS = 1e-9
QUANTILE_REL = 1e-7


def _scipy_cdf_sf(q: np.ndarray, k: int, df: float) -> tuple[np.ndarray, np.ndarray]:
    with np.errstate(all="ignore"):
        return sps.studentized_range.cdf(q, k, df), sps.studentized_range.sf(q, k, df)


@pytest.mark.parametrize("df", [10, 1996, math.inf])
@pytest.mark.parametrize("k", [2, 4, 11])
def test_cdf_sf_match_scipy(k, df):
    q = QS[[0, 2, 4, 6, 9]]
    cdf, sf = _scipy_cdf_sf(q, k, df)
    np.testing.assert_allclose(tukey_range.cdf(q, k, df), cdf, rtol=0, atol=SF_ABS)
    np.testing.assert_allclose(tukey_range.sf(q, k, df), sf, rtol=0, atol=SF_ABS)


@pytest.mark.slow
@pytest.mark.parametrize("df", DFS)
@pytest.mark.parametrize("k", KS)
def test_cdf_sf_match_scipy_on_the_grid(k, df):
    cdf, sf = _scipy_cdf_sf(QS, k, df)
    np.testing.assert_allclose(tukey_range.cdf(QS, k, df), cdf, rtol=0, atol=SF_ABS)
    np.testing.assert_allclose(tukey_range.sf(QS, k, df), sf, rtol=0, atol=SF_ABS)


@pytest.mark.parametrize("df", [2, 5, 30, 1996, 10000, math.inf])
@pytest.mark.slow
def test_k2_upper_tail_is_twice_student_t_down_to_1e_minus_30(df):
    # The range of two normals is |Z1 - Z2| = sqrt(2) |Z|, so Q = sqrt(2) |T_df|: an exact
    # form whose tail scipy's t computes to full relative precision.
    q = np.array([0.1, 1.0, 3.0, 6.0, 10.0, 15.0, 25.0, 40.0, 80.0, 200.0, 1e3, 1e4, 1e6, 1e7])
    exact = 2 * sps.t.sf(q / math.sqrt(2), df)
    keep = exact > 1e-30
    assert (exact[keep] < 1e-12).any()
    np.testing.assert_allclose(tukey_range.sf(q, 2, df)[keep], exact[keep], rtol=1e-9)
    np.testing.assert_allclose(tukey_range.cdf(q, 2, df), 1 - exact, rtol=0, atol=1e-14)


@pytest.mark.parametrize(("k", "df"), [(3, 30), (5, 1996), (11, 1996), (11, math.inf)])
def test_far_upper_tail_tends_to_the_union_bound(k, df):
    # Q > q is the union of the C(k, 2) pairs' events sqrt(2) |T| > q, which become
    # disjoint far out: the sf sits below C(k, 2) times one pair's tail and tends to it
    # (where scipy's 1 - cdf stops at ~6e-13).
    q = np.array([12.0, 16.0, 20.0])
    pair = 2 * sps.t.sf(q / math.sqrt(2), df)
    ratio = tukey_range.sf(q, k, df) / (math.comb(k, 2) * pair)
    assert (ratio <= 1 + 1e-9).all() and (np.diff(ratio) > 0).all()
    assert ratio[-1] > (0.99 if df < 100 else 1 - 1e-9)


@pytest.mark.parametrize("k", KS)
@pytest.mark.slow
def test_cdf_and_sf_are_complements_and_monotone(k):
    q = np.linspace(0.0, 12.0, 49)
    cdf, sf = tukey_range.cdf(q, k, 30), tukey_range.sf(q, k, 30)
    np.testing.assert_allclose(cdf + sf, 1.0, rtol=0, atol=1e-13)
    assert (np.diff(cdf) >= 0).all() and (np.diff(sf) <= 0).all()


@pytest.mark.parametrize(
    ("level", "k", "df"),
    [(0.95, 3, 10), (0.95, 4, 1996), (0.99, 5, 60), (0.95, 11, 5489), (0.5, 20, 3)],
)
@pytest.mark.slow
def test_quantile_matches_scipy(level, k, df):
    expected = sps.studentized_range.ppf(level, k, df)
    assert tukey_range.quantile(level, k, df) == pytest.approx(expected, rel=QUANTILE_REL)


@pytest.mark.parametrize(
    ("k", "df"),
    [(k, df) for k in KS for df in DFS if df >= 30]
    # small df: a root find costs seconds there (cdf and sf meet scipy on the whole grid
    # above); a few corners keep the suite's time in bounds
    + [pytest.param(k, df, marks=pytest.mark.slow) for k in (2, 4, 11) for df in (2, 5, 10)],
)
def test_quantile_inverts_the_cdf_on_the_grid(k, df):
    for level in (0.01, 0.5, 0.95, 0.99, 1 - 1e-12):
        q = tukey_range.quantile(level, k, df)
        if level > 0.5:
            assert tukey_range.sf(q, k, df) == pytest.approx(1 - level, rel=1e-9)
        else:
            assert tukey_range.cdf(q, k, df) == pytest.approx(level, rel=1e-9)


@pytest.mark.parametrize(
    ("level", "k", "df", "table", "digits"),
    [
        # Harter (1960) / the usual textbook table of upper points of the studentized range
        (0.95, 3, 10, 3.877, 3),
        (0.95, 4, 20, 3.958, 3),
        (0.99, 5, 60, 4.82, 2),
        (0.95, 10, math.inf, 4.474, 3),
        # k = 2, df = inf: sqrt(2) z_0.975
        (0.95, 2, math.inf, math.sqrt(2) * 1.959963984540054, 12),
    ],
)
def test_quantile_known_answers(level, k, df, table, digits):
    assert round(tukey_range.quantile(level, k, df), digits) == pytest.approx(table)


def test_edge_values_of_q():
    q = np.array([-1.0, 0.0, 1e-300, 1e6, math.inf, math.nan])
    cdf, sf = tukey_range.cdf(q, 4, 1996), tukey_range.sf(q, 4, 1996)
    np.testing.assert_array_equal(cdf[:2], [0.0, 0.0])
    np.testing.assert_array_equal(sf[:2], [1.0, 1.0])
    assert cdf[2] < 1e-300 and sf[2] == 1.0
    assert cdf[3] == 1.0 and 0.0 <= sf[3] < 1e-300
    assert (cdf[4], sf[4]) == (1.0, 0.0)
    assert np.isnan(cdf[5]) and np.isnan(sf[5])
    assert tukey_range.sf(3.0, 4, 1996).shape == ()


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: tukey_range.sf(1.0, 1, 10), "k must be an integer >= 2"),
        (lambda: tukey_range.sf(1.0, 2.5, 10), "k must be an integer >= 2"),
        (lambda: tukey_range.cdf(1.0, 3, 0), "df must be > 0"),
        (lambda: tukey_range.quantile(0.95, 3, math.nan), "df must be > 0"),
        (lambda: tukey_range.quantile(1.0, 3, 10), r"level must be in \(0, 1\)"),
    ],
)
def test_bad_parameters_say_which(call, message):
    with pytest.raises(ValueError, match=message):
        call()


# --------------------------------------------------------------------------- tukey()


def _runs(groups: list[np.ndarray]) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "policy": np.repeat(
                [f"p{i:02d}" for i in range(len(groups))], [len(g) for g in groups]
            ),
            "mean_regret": np.concatenate(groups),
        }
    )


def _assert_like_scipy(groups: list[np.ndarray], level: float) -> None:
    table = tukey(None, level, _runs(groups))
    res = sps.tukey_hsd(*groups)
    ci = res.confidence_interval(confidence_level=level)
    i, j = np.array(list(combinations(range(len(groups)), 2))).T
    assert list(table.columns) == list(TUKEY_COLUMNS)
    np.testing.assert_array_equal(table["mean_diff"], res.statistic[i, j])
    np.testing.assert_allclose(table["p"], res.pvalue[i, j], rtol=0, atol=SF_ABS)
    # the CI's error is the quantile's, times the standard error
    scale = np.abs(ci.high[i, j] - res.statistic[i, j])
    for column, expected in (("ci_low", ci.low[i, j]), ("ci_high", ci.high[i, j])):
        assert (np.abs(table[column] - expected) <= QUANTILE_REL * scale).all()
    np.testing.assert_array_equal(table["significant"], res.pvalue[i, j] < 1 - level)


def _groups(seed: int, k: int, equal: bool) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    sizes = [40] * k if equal else rng.integers(2, 60, size=k)
    return [rng.normal(0.15 * g, 1.0, size=n) for g, n in enumerate(sizes)]


@pytest.mark.parametrize(("k", "equal", "level"), [(3, True, 0.95), (4, False, 0.99)])
@pytest.mark.slow
def test_tukey_matches_scipy(k, equal, level):
    _assert_like_scipy(_groups(10 + k, k, equal), level)


@pytest.mark.slow
@pytest.mark.parametrize("equal", [True, False])
@pytest.mark.parametrize("k", [2, 5, 8, 11])
def test_tukey_matches_scipy_more_groups(k, equal):
    _assert_like_scipy(_groups(20 + k, k, equal), 0.95)


def test_tukey_zero_variance_groups_like_scipy():
    # every group constant: the standard error is 0, so a difference is infinitely
    # significant (p = 0) and no difference is undefined (NaN), the CI a point
    groups = [np.full(5, 1.0), np.full(5, 1.0), np.full(5, 2.0)]
    table = tukey(None, 0.95, _runs(groups))
    assert np.isnan(table["p"][0]) and list(table["p"][1:]) == [0.0, 0.0]
    assert list(table["significant"]) == [False, True, True]
    np.testing.assert_array_equal(table["ci_low"], table["mean_diff"])
    np.testing.assert_array_equal(table["ci_high"], table["mean_diff"])


def test_tukey_refuses_a_bad_level():
    with pytest.raises(ValueError, match="confidence level must be in"):
        tukey(None, 1.5, _runs(_groups(1, 3, True)))
