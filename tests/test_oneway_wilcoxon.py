"""The ANOVA's F and p (analysis.oneway) and the paired Wilcoxon p (analysis.paired)
against scipy.stats, bit for bit: they follow scipy's arithmetic through scipy.special
so that a study's main process need not import scipy.stats."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import warnings

import numpy as np
import pandas as pd
import pytest
from scipy import stats as sps

from analysis.oneway import _f_oneway, _one_way
from analysis.paired import _wilcoxon_p, difference_stats

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study


def _anova_grid() -> list[list[np.ndarray]]:
    rng = np.random.default_rng(20261221)
    cases = []
    for k in (2, 3, 5, 11):
        for size in (2, 3, 17, 250):
            for scale in (1e-3, 1.0, 1e4):
                sizes = rng.integers(2, size + 1, k) if size > 2 else np.full(k, 2)
                groups = [scale * rng.standard_normal(s) + rng.normal(0, scale) for s in sizes]
                cases.append(groups)
                cases.append([np.round(g / scale, 1) for g in groups])  # ties
                cases.append([1e6 + g * 1e-3 for g in groups])  # naive sums lose digits here
    # the per-event unit: about 2,000 values per group, and one group of 10,000
    cases.append([rng.gamma(2.0, 0.1, 2016) + 0.01 * i for i in range(5)])
    cases.append([rng.standard_normal(10_000), rng.standard_normal(40) + 0.2])
    # a group of constant values beside varying ones
    cases.append([np.full(30, 0.25), rng.standard_normal(30), rng.standard_normal(12)])
    return cases


@pytest.mark.parametrize("groups", _anova_grid())
def test_the_anova_is_scipys_f_oneway_bit_for_bit(groups):
    got = _one_way(groups, "run")
    want = sps.f_oneway(*groups)
    np.testing.assert_array_equal([got.f, got.p], [want.statistic, want.pvalue])


@pytest.mark.parametrize(
    "groups",
    [
        [np.full(4, 1e6 + 0.1), np.full(3, 2.3)],  # every group constant: F = inf
        [np.full(5, 0.7), np.full(2, 0.7), np.full(3, 0.7)],  # one value: NaN
        [np.full(6, 1.0), np.array([])],  # an empty group: NaN
        [np.array([0.1, 0.2, np.nan]), np.array([0.3, 0.4])],  # NaN propagates
    ],
)
def test_scipys_own_guards_are_kept(groups):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # scipy warns of constant or too small input
        want = sps.f_oneway(*groups)
    np.testing.assert_array_equal(_f_oneway(groups), [want.statistic, want.pvalue])


def _wilcoxon_grid() -> list[np.ndarray]:
    rng = np.random.default_rng(51)
    cases = []
    for n in (51, 52, 77, 100, 233, 500, 1000):
        scale = 10.0 ** rng.integers(-3, 5)
        d = scale * (rng.standard_normal(n) + rng.normal(0, 0.3))
        cases.append(d)
        cases.append(np.round(d / scale * 3) * scale / 3)  # ties, and zeros among them
        cases.append(rng.integers(-3, 4, n).astype(float))  # mostly ties, many zeros
        cases.append(np.abs(d) + 1.0)  # every run lower for the reference
        cases.append(np.where(rng.random(n) < 0.5, 0.0, d))  # half zeros
        one = np.zeros(n)
        one[rng.integers(n)] = rng.normal()
        cases.append(one)  # one non-zero difference left
        cases.append(np.r_[d[:10], -d[:10], d[20:]])  # ties of |d| with opposite signs
    for n in (14, 30, 50):  # scipy's normal approximation below 51: ties or zeros
        cases.append(np.round(rng.standard_normal(n), 1))
        cases.append(np.r_[0.0, rng.standard_normal(n - 1)])
    return cases


@pytest.mark.parametrize("diff", _wilcoxon_grid())
def test_the_wilcoxon_p_is_scipys_normal_approximation_bit_for_bit(diff, monkeypatch):
    want = sps.wilcoxon(diff, zero_method="wilcox").pvalue

    def refused(*args, **kwargs):
        raise AssertionError("scipy.stats.wilcoxon called where scipy.special would do")

    monkeypatch.setattr(sps, "wilcoxon", refused)
    assert _wilcoxon_p(diff) == want
    assert difference_stats(diff)["wilcoxon_p"] == want


@pytest.mark.parametrize(
    "diff",
    [
        np.array([1.0, 2.0, 3.0, -4.0]),  # exact distribution
        np.random.default_rng(3).standard_normal(50),  # exact, the largest n
        np.array([1.0, 1.0, -2.0, 3.0, 0.0, 5.0]),  # permutation test: ties and a zero
        np.r_[np.zeros(5), 1.5],  # permutation test: one non-zero of 6
    ],
)
def test_small_samples_still_get_scipys_exact_or_permutation_p(diff):
    want = sps.wilcoxon(diff, zero_method="wilcox").pvalue
    assert _wilcoxon_p(diff) == want


@pytest.mark.slow
def test_the_analysis_after_a_study_does_not_import_scipy_stats(tmp_path):
    # what a study imports while its runs go (run._STATISTICS), then its analysis: an
    # ANOVA by run and by event and a paired table of 60 runs (a Wilcoxon above 50)
    folder = write_study(tmp_path / "study", make_ledger(runs=60, events=30))
    code = textwrap.dedent(
        f"""
        import importlib, sys
        from mission.cli import main, run
        for module in run._STATISTICS:
            importlib.import_module(module)
        assert main(["analyze", {str(folder)!r}, "--no-figures"]) == 0
        assert "scipy.stats" not in sys.modules, "scipy.stats was imported"
        """
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    anova = pd.read_csv(folder / "anova.csv")
    table = pd.read_csv(folder / "paired.csv")
    assert anova["p"].notna().all() and (table["runs"] == 60).all()
    assert table["wilcoxon_p"].between(0, 1).all()
