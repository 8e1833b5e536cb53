"""The ANOVA, Tukey HSD and Wilcoxon tests of a study (``scipy.stats``'), held to the
numbers of the statistics derived by hand before them (tests/data/stats_values.json,
written at aba13b5 by tests/make_stats_values.py), and their behaviour at the edges."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from analysis.oneway import TUKEY_P_FLOOR, anova, format_p, tukey
from analysis.paired import difference_stats

try:
    import make_stats_values as made
except ImportError:  # tests/ imported as a package
    from tests import make_stats_values as made

STORED = json.loads((Path(__file__).parent / "data" / "stats_values.json").read_text())

#: F, p and eta squared of the ANOVA, the Wilcoxon p, the means and t intervals:
#: the same arithmetic as before (scipy's, reached through scipy.special), so any
#: CPU's rounding, no more
REL = 1e-12
#: Tukey's p: scipy's studentized range is 1 - its cdf, integrated to an absolute error
#: of 1e-11 (its ``epsabs``), where the old rules kept every digit (found: 2.5e-14)
TUKEY_P_ABS = TUKEY_P_FLOOR
#: Tukey's interval: scipy's critical value against the old root of the old integral,
#: relative to the interval's half-width (found: 4e-13)
TUKEY_CI_REL = 1e-10


def _array(values: list) -> np.ndarray:
    return np.array([math.nan if v is None else v for v in values], dtype=float)


def _close(got, want: list, rel: float = REL) -> None:
    np.testing.assert_allclose(np.asarray(got, dtype=float), _array(want), rtol=rel, atol=0)


@pytest.mark.parametrize("name", [s[0] for s in made.STUDIES])
def test_the_tests_give_the_numbers_of_the_hand_derived_statistics(name):
    kwargs, dropped = next((k, d) for n, k, d in made.STUDIES if n == name)
    got, want = made.study_values(kwargs, dropped), STORED[name]
    for unit in ("anova_run", "anova_event"):
        assert got[unit]["df"] == want[unit]["df"]
        for field in ("f", "p", "eta_squared"):
            _close([got[unit][field]], [want[unit][field]])
    for level in made.LEVELS:
        g, w = got[f"tukey_{level}"], want[f"tukey_{level}"]
        assert g["pairs"] == w["pairs"]
        _close(g["mean_diff"], w["mean_diff"])
        np.testing.assert_allclose(_array(g["p"]), _array(w["p"]), rtol=0, atol=TUKEY_P_ABS)
        radius = np.abs(_array(w["ci_high"]) - _array(w["mean_diff"]))
        for end in ("ci_low", "ci_high"):
            assert (np.abs(_array(g[end]) - _array(w[end])) <= TUKEY_CI_REL * radius).all(), end
    assert got["paired"]["rows"] == want["paired"]["rows"]
    for column in ("mean_diff", "ci_low", "ci_high", "wilcoxon_p"):
        _close(got["paired"][column], want["paired"][column])


def test_the_wilcoxon_p_is_the_hand_derived_one():
    # exact p below 51 differences, the normal approximation above and with ties
    got = [difference_stats(d)["wilcoxon_p"] for d in made.wilcoxon_cases()]
    _close(got, STORED["wilcoxon_p"])


def _runs(groups: list[np.ndarray]) -> pd.DataFrame:
    names = [f"p{i:02d}" for i in range(len(groups))]
    return pd.DataFrame(
        {
            "policy": np.repeat(names, [len(g) for g in groups]),
            "mean_regret": np.concatenate(groups),
        }
    )


@pytest.mark.parametrize(
    ("level", "sizes", "table", "digits"),
    [
        # Harter (1960) / the usual textbook table of upper points of the studentized range
        (0.95, (4, 4, 5), 3.877, 3),  # k = 3, df = 10
        (0.95, (6, 6, 6, 6), 3.958, 3),  # k = 4, df = 20
        (0.99, (13,) * 5, 4.82, 2),  # k = 5, df = 60
    ],
)
def test_tukey_intervals_use_the_tabled_studentized_range(level, sizes, table, digits):
    rng = np.random.default_rng(len(sizes))
    groups = [rng.normal(0.3 * g, 1.0, n) for g, n in enumerate(sizes)]
    pairs = tukey(None, level, _runs(groups))
    df = sum(sizes) - len(sizes)
    mse = sum((len(g) - 1) * g.var(ddof=1) for g in groups) / df
    i, j = np.triu_indices(len(sizes), 1)
    n = np.asarray(sizes, dtype=float)
    # Tukey-Kramer: the critical value times sqrt(MSE (1/n_i + 1/n_j) / 2)
    q = (pairs["ci_high"] - pairs["mean_diff"]) / np.sqrt(mse * (1 / n[i] + 1 / n[j]) / 2)
    assert np.round(q, digits).tolist() == pytest.approx([table] * len(pairs))
    assert (pairs["ci_low"] < pairs["mean_diff"]).all()


def test_tukey_of_constant_groups():
    # every group constant: the standard error is 0, so a difference is infinitely
    # significant (p = 0) and no difference is undefined (NaN), the CI a point
    groups = [np.full(5, 1.0), np.full(5, 1.0), np.full(5, 2.0)]
    table = tukey(None, 0.95, _runs(groups))
    assert np.isnan(table["p"][0]) and list(table["p"][1:]) == [0.0, 0.0]
    assert list(table["significant"]) == [False, True, True]
    np.testing.assert_array_equal(table["ci_low"], table["mean_diff"])
    np.testing.assert_array_equal(table["ci_high"], table["mean_diff"])


@pytest.mark.parametrize(
    ("level", "groups", "message"),
    [
        (1.5, [np.arange(3.0), np.arange(4.0)], "confidence level must be in"),
        (0.95, [np.array([1.0, np.inf]), np.arange(4.0)], "mean regret per run is infinite"),
    ],
)
def test_tukey_refuses_what_it_cannot_answer(level, groups, message):
    with pytest.raises(ValueError, match=message):
        tukey(None, level, _runs(groups))


def test_tukey_with_one_run_a_policy_is_empty():
    table = tukey(None, 0.95, _runs([np.array([1.0]), np.arange(3.0)]))
    assert table.empty and "p" in table.columns


def test_a_tukey_p_below_scipys_precision_is_printed_as_a_bound():
    rng = np.random.default_rng(8)
    table = tukey(None, 0.95, _runs([rng.normal(0, 0.01, 50), rng.normal(5, 0.01, 50)]))
    p = float(table["p"][0])
    assert 0 <= p < TUKEY_P_FLOOR  # the true p is about 1e-300
    assert format_p(p, TUKEY_P_FLOOR) == "< 1e-11"
    assert format_p(0.0123, TUKEY_P_FLOOR) == "0.0123"


@pytest.mark.parametrize(
    ("groups", "f", "p", "eta"),
    [
        ([np.full(4, 1e6 + 0.1), np.full(3, 2.3)], math.inf, 0.0, 1.0),  # no spread within
        ([np.full(5, 0.7), np.full(2, 0.7), np.full(3, 0.7)], math.nan, math.nan, math.nan),
        ([np.arange(5.0)], math.nan, math.nan, math.nan),  # one policy
        ([np.array([1.0]), np.array([2.0])], math.nan, math.nan, math.nan),  # no df within
    ],
)
def test_the_anova_of_degenerate_groups_is_inf_or_nan_not_an_error(groups, f, p, eta):
    result = anova(None, _runs(groups))
    np.testing.assert_array_equal([result.f, result.p, result.eta_squared], [f, p, eta])


def test_eta_squared_is_the_between_share_of_the_sum_of_squares():
    rng = np.random.default_rng(9)
    groups = [rng.normal(g, 1.0, 20 + g) for g in range(4)]
    values = np.concatenate(groups)
    between = sum(len(g) * (g.mean() - values.mean()) ** 2 for g in groups)
    total = ((values - values.mean()) ** 2).sum()
    assert anova(None, _runs(groups)).eta_squared == pytest.approx(between / total, rel=1e-12)


@pytest.mark.slow
def test_scipy_stats_is_imported_by_the_tests_not_by_the_modules(tmp_path):
    # the figure workers import these modules: scipy.stats (a second of CPU) must wait
    # for a test to be computed
    code = (
        "import sys\n"
        "import analysis.tables, analysis.html_report, analysis.comparison, analysis.paired\n"
        "import analysis.figures.regret, analysis.figures.sweep, mission.cli.run\n"
        "assert 'scipy.stats' not in sys.modules, 'scipy.stats imported'\n"
        "import numpy as np, pandas as pd\n"
        "from analysis.oneway import anova\n"
        "anova(None, pd.DataFrame({'policy': ['a'] * 3 + ['b'] * 3, 'mean_regret': np.arange(6.0)}))\n"
        "assert 'scipy.stats' in sys.modules\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
