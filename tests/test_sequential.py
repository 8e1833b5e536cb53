"""analysis.sequential: the runs a cell needs before its paired differences are known to
a half-width, with a confidence sequence that keeps its coverage however often it is
looked at (a fixed-sample t interval looked at after every block does not)."""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from analysis.primary import METRICS, Primary
from analysis.regimes import cell_regime
from analysis.runs import t_quantile
from analysis.sequential import cs_half_width, mixture_rho, stopping_point

ALPHA = 0.05
MIN_RUNS, BLOCK, RUNS = 10, 5, 200


def _running(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, running mean, running sample sd) of each row of ``x``."""
    n = np.arange(1, x.shape[1] + 1, dtype=float)
    mean = np.cumsum(x, axis=1) / n
    var = (np.cumsum(x * x, axis=1) - n * mean**2) / np.maximum(n - 1, 1)
    return n, mean, np.sqrt(np.maximum(var, 0.0))


def _misses(x: np.ndarray, mu: float) -> tuple[float, float]:
    """Share of sequences that some look (MIN_RUNS, then every BLOCK runs) excludes
    ``mu`` from: with the confidence sequence, and with the fixed-sample t interval."""
    n, mean, sd = _running(x)
    looks = np.arange(MIN_RUNS, x.shape[1] + 1, BLOCK) - 1
    cs = cs_half_width(sd[:, looks], n[looks], ALPHA, mixture_rho(ALPHA, MIN_RUNS))
    t = np.array([t_quantile(1 - ALPHA / 2, k - 1) for k in n[looks]])
    fixed = t * sd[:, looks] / np.sqrt(n[looks])
    off = np.abs(mean[:, looks] - mu)
    return float((off > cs).any(axis=1).mean()), float((off > fixed).any(axis=1).mean())


@pytest.mark.parametrize(
    ("draw", "mu"),
    [
        (lambda rng, size: rng.normal(3.0, 2.0, size), 3.0),
        # skewed like a sum of a few heavy terms (skewness 0.5)
        (lambda rng, size: rng.gamma(16.0, 1.0, size), 16.0),
    ],
    ids=["normal", "gamma16"],
)
def test_the_confidence_sequence_keeps_its_coverage_over_every_look(draw, mu):
    x = draw(np.random.default_rng(5), (2000, RUNS))
    cs_miss, fixed_miss = _misses(x, mu)
    # measured here: 3.5% (normal) and 4.2% (gamma 16) over 39 looks; 2000 sequences
    # give a standard error of about 0.5%
    assert cs_miss <= ALPHA + 0.015
    # the fixed interval looked at 39 times: 28% of sequences are excluded somewhere
    assert fixed_miss > 4 * ALPHA


def test_the_sequence_is_wider_than_a_fixed_interval_but_not_by_much():
    rho = mixture_rho(ALPHA, MIN_RUNS)
    for n in (10, 100, 1000):
        ratio = cs_half_width(1.0, n, ALPHA, rho) / (t_quantile(0.975, n - 1) / math.sqrt(n))
        assert 1.0 < ratio < 2.5, n


def test_a_rule_that_stops_at_its_first_narrow_look_keeps_its_coverage():
    rng = np.random.default_rng(9)
    covered = 0
    sequences = 600
    rho = mixture_rho(ALPHA, MIN_RUNS)
    for _ in range(sequences):
        x = rng.normal(1.0, 4.0, RUNS)
        stop = stopping_point(x, 1.2, MIN_RUNS, BLOCK)
        n = stop.runs
        half = cs_half_width(x[:n].std(ddof=1), n, ALPHA, rho)
        covered += abs(x[:n].mean() - 1.0) <= half
    assert covered / sequences >= 1 - ALPHA - 0.02


def _oracle(d: np.ndarray, h: float, min_runs: int, block: int, ref=None) -> int:
    """The first look at which every column's half-width is <= the target, by brute force."""
    rho = mixture_rho(ALPHA, min_runs)
    n = len(d)
    looks = sorted({*range(min_runs, n + 1, block), n})
    for k in looks:
        target = h * abs(ref[:k].mean()) if ref is not None else h
        widths = [cs_half_width(d[:k, j].std(ddof=1), k, ALPHA, rho) for j in range(d.shape[1])]
        if max(widths) <= target:
            return k
    return n


def test_stopping_point_is_the_first_look_every_difference_is_narrow_enough():
    rng = np.random.default_rng(3)
    d = np.column_stack([rng.normal(0, 1, 60), rng.normal(5, 3, 60)])
    for h in (0.8, 1.5, 3.0, 100.0, 0.01):
        stop = stopping_point(d, h, 10, 7)
        assert stop.runs == _oracle(d, h, 10, 7), h
        assert stop.reached == (stop.half_width <= h)
    assert stopping_point(d, 0.01, 10, 7).runs == 60  # never: every run is needed
    assert not stopping_point(d, 0.01, 10, 7).reached
    ref = rng.normal(50, 5, 60)
    stop = stopping_point(d, 0.05, 10, 7, relative_to=ref)
    assert stop.runs == _oracle(d, 0.05, 10, 7, ref)
    assert stop.target == pytest.approx(0.05 * abs(ref[: stop.runs].mean()))


def test_a_cell_reports_the_runs_it_needed():
    rng = np.random.default_rng(4)
    world = rng.normal(100, 30, 40)
    a = world + rng.normal(0, 2, 40)
    b = world + 10 + rng.normal(0, 2, 40)
    rows = [
        {"policy": p, "run": r, "final_cum_regret": v[r], "reward_sum": -v[r]}
        for p, v in (("a", a), ("b", b))
        for r in range(40)
    ]
    runs = pd.DataFrame(rows).sample(frac=1.0, random_state=1)  # any order: run order is used
    rule = {"half_width": 2.0, "min_runs": 10, "block": 5}
    row = cell_regime(runs, Primary(METRICS["regret"], "t"), "b", sequential=rule)
    assert row["runs_needed"] == _oracle((a - b)[:, None], 2.0, 10, 5)
    assert row["stop_reached"] and row["stop_half_width"] <= 2.0
    assert "runs_needed" not in cell_regime(runs, Primary(METRICS["regret"], "t"), "b")
