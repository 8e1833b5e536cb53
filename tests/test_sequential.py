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
from analysis.sequential import (
    cs_half_width,
    mixture_rho,
    sequence_half_width,
    stopping_point,
)

ALPHA = 0.05
MIN_RUNS, BLOCK, RUNS = 10, 5, 200


def _running(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(n, running mean, running sample sd) of each row of ``x``."""
    n = np.arange(1, x.shape[1] + 1, dtype=float)
    mean = np.cumsum(x, axis=1) / n
    var = (np.cumsum(x * x, axis=1) - n * mean**2) / np.maximum(n - 1, 1)
    return n, mean, np.sqrt(np.maximum(var, 0.0))


def _misses(
    x: np.ndarray, mu: float, min_runs: int = MIN_RUNS, block: int = BLOCK, width=None
) -> tuple[float, float]:
    """Share of sequences that some look (``min_runs``, then every ``block`` runs)
    excludes ``mu`` from: with the confidence sequence (``width``: default the
    corrected one), and with the fixed-sample t interval."""
    width = width or sequence_half_width
    n, mean, sd = _running(x)
    looks = np.arange(min_runs, x.shape[1] + 1, block) - 1
    cs = width(sd[:, looks], n[looks], ALPHA, mixture_rho(ALPHA, min_runs))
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
    # measured here: 2.4% (normal) and 3.0% (gamma 16) over 39 looks; 2000 sequences
    # give a standard error of about 0.5%
    assert cs_miss <= ALPHA + 0.01
    # the fixed interval looked at 39 times: 28% of sequences are excluded somewhere
    assert fixed_miss > 4 * ALPHA


def test_the_small_sample_correction_keeps_an_early_first_look_covered():
    x = np.random.default_rng(6).normal(0.0, 1.0, (2000, 60))
    corrected, _ = _misses(x, 0.0, min_runs=4, block=2)
    plain, _ = _misses(x, 0.0, min_runs=4, block=2, width=cs_half_width)
    # measured here: 4.8% with the correction, 10.2% without (looks after 4, 6, ... 60)
    assert corrected <= ALPHA + 0.01
    assert plain > ALPHA + 0.02  # the uncorrected sequence is not valid this early


def test_the_sequence_is_wider_than_a_fixed_interval_but_not_by_much():
    rho = mixture_rho(ALPHA, MIN_RUNS)
    for n in (10, 100, 1000):
        ratio = sequence_half_width(1.0, n, ALPHA, rho) / (t_quantile(0.975, n - 1) / math.sqrt(n))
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
        half = sequence_half_width(x[:n].std(ddof=1), n, ALPHA, rho)
        covered += abs(x[:n].mean() - 1.0) <= half
    assert covered / sequences >= 1 - ALPHA - 0.02


def _oracle(d: np.ndarray, h: float, min_runs: int, block: int, ref=None) -> int:
    """The first look at which every column's half-width is <= the target, by brute force."""
    rho = mixture_rho(ALPHA, min_runs)
    n = len(d)
    looks = sorted({*range(min_runs, n + 1, block), n})
    for k in looks:
        target = h * abs(ref[:k].mean()) if ref is not None else h
        widths = [
            sequence_half_width(d[:k, j].std(ddof=1), k, ALPHA, rho) for j in range(d.shape[1])
        ]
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
    rule = {"half_width": 2.0, "min_runs": 10, "block": 5}  # (the bound is min_runs >= 5)
    row = cell_regime(runs, Primary(METRICS["regret"], "t"), "b", sequential=rule)
    assert row["runs_needed"] == _oracle((a - b)[:, None], 2.0, 10, 5)
    assert row["stop_reached"] and row["stop_half_width"] <= 2.0
    assert "runs_needed" not in cell_regime(runs, Primary(METRICS["regret"], "t"), "b")


def test_a_study_reports_where_its_rule_stops(tmp_path):
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from analysis_fixtures import make_ledger, write_study

    import analysis
    from analysis.digest import read_digest

    folder = write_study(tmp_path / "study", make_ledger(runs=12, events=60, seed=3))
    assert analysis.analyze(folder).stop is None  # not asked
    (folder / "scenario.resolved.yaml").write_text(
        "name: synthetic\nanalysis:\n  sequential: {half_width: 2.0, min_runs: 5, block: 2}\n"
    )
    stop = analysis.analyze(folder).stop
    runs = read_digest(folder).runs
    wide = runs.pivot(index="run", columns="policy", values="final_cum_regret")
    ref = "informed_static"  # the default crossover reference
    others = ["random", "linucb_hybrid"]
    want = stopping_point(wide[others].sub(wide[ref], axis=0).to_numpy(), 2.0, 5, 2)
    assert (stop.runs, stop.reached) == (want.runs, want.reached)
    assert stop.half_width == pytest.approx(want.half_width)


def test_the_rule_as_a_study_stops_on_it_keeps_its_coverage():
    """``rule_stop`` as ``stop:`` uses it: three policies' per-run values (skewed, like a
    run's final regret), two paired differences from the reference, looks after 10, 20,
    ..., 100 runs. At the point where it stops, both differences' intervals (the
    sequence's half-width) hold the true differences in at least 95% of studies."""
    from analysis.sequential import rule_stop

    rng = np.random.default_rng(11)
    studies, runs = 1000, 100
    truth = np.array([0.0, 2.0, -1.0])  # the policies' true means, reference first
    rho = mixture_rho(ALPHA, 10)
    covered, stopped_early = 0, 0
    for _ in range(studies):
        world = rng.gamma(4.0, 2.0, (runs, 1))  # common random numbers: shared per run
        values = world + truth + rng.gamma(4.0, 1.0, (runs, 3)) - 4.0
        stop = rule_stop(values, ["ref", "a", "b"], "ref", True, 1.5, 10, 10)
        n = stop.runs
        stopped_early += n < runs
        d = values[:n, 1:] - values[:n, [0]]
        half = sequence_half_width(d.std(axis=0, ddof=1), n, ALPHA, rho)
        covered += bool(np.all(np.abs(d.mean(axis=0) - truth[1:]) <= half))
    # measured here: 99.2% of 1000 studies covered; every one stopped before 100 runs
    # (median 50): the sequence holds at every look, so at its stopping point too
    assert covered / studies >= 1 - ALPHA
    assert stopped_early / studies > 0.9  # the rule does stop: the coverage is of its stops
