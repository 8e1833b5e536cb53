"""The digest's compiled group-by sums (analysis/digest_kernel.py) give pandas' and numpy's
bits exactly: per_run, event_moments and the outcome tables, on random ledgers (unsorted,
groups of different sizes, values of both signs and of very different magnitudes,
where plain summation would differ in the last bits) and on a real study's columns;
and where a value is not finite, or Numba is missing or broken, the pandas code runs."""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import hide_numba, small_scenario

from analysis import digest, runs, stats
from analysis.digest import DIGEST_COLUMNS, digest_frame, read_digest
from analysis.load import frame_from_columns
from mission.study import run_study

pytestmark = pytest.mark.skipif(
    importlib.util.find_spec("numba") is None, reason="Numba is not installed"
)

ROOT = Path(__file__).resolve().parents[1]
POLICIES = ("random", "informed_static", "linucb_hybrid", "klempucb")
TABLES = ("runs", "curves", "first_run", "bins", "actors", "actor_runs", "tasks")


@pytest.fixture
def kernels():
    """The kernels, loaded as a study's main process has them: Numba running (the
    digest uses them only then, ``runs.compiled_kernels``)."""
    loaded = runs._load_kernels()
    assert loaded is not None and runs.compiled_kernels() is loaded
    return loaded


def random_ledger(seed: int, shuffle: bool = True) -> pd.DataFrame:
    """Runs of every policy, each with its own number of events; values spread over
    twenty orders of magnitude, both signs, and the rows out of order."""
    rng = np.random.default_rng(seed)
    parts = []
    for run in rng.permutation(9)[:7]:
        for p, policy in enumerate(POLICIES):
            n = int(rng.integers(1, 60)) + 20 * p
            event = np.arange(n, dtype=np.int32)
            scale = 10.0 ** rng.uniform(-10, 10, n)
            regret = rng.normal(0, 1, n) * scale
            parts.append(
                pd.DataFrame(
                    {
                        "run": np.int32(run),
                        "policy": policy,
                        "event": event,
                        "hours": np.cumsum(rng.exponential(0.3, n)),
                        "actor": rng.choice(["Hab-1", "Earth-1", "Earth-2"], n),
                        "asleep": rng.random(n) < 0.3,
                        "cost": rng.normal(0, 1, n) * 10.0 ** rng.uniform(-8, 8, n),
                        "reward": rng.normal(0, 1, n) * scale[::-1],
                        "regret": regret,
                        "cum_regret": np.cumsum(regret),
                    }
                )
            )
    ledger = pd.concat(parts, ignore_index=True)
    # categories in neither appearance nor alphabetical order, one of them unused
    for column, extra in (("policy", "unused"), ("actor", "EVA-1")):
        names = sorted(set(ledger[column]), reverse=True) + [extra]
        ledger[column] = pd.Categorical(ledger[column], categories=names)
    if shuffle:
        ledger = ledger.iloc[rng.permutation(len(ledger))].reset_index(drop=True)
    return ledger


def _sums_differ_from_plain_ones(ledger: pd.DataFrame) -> bool:
    """Whether these values tell Kahan's sums from plain ones (else a kernel that summed
    plainly would pass the tests)."""
    grouped = ledger.groupby(["policy", "run"], observed=True)["regret"]
    plain = grouped.apply(lambda v: np.add.reduce(v.to_numpy()))  # pairwise, not Kahan
    by_row = grouped.apply(lambda v: float(np.cumsum(v.to_numpy())[-1]))
    return not (np.array_equal(grouped.sum(), plain) and np.array_equal(grouped.sum(), by_row))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("shuffle", [False, True])
def test_per_run_and_event_moments_are_pandas_bits(kernels, seed, shuffle):
    ledger = random_ledger(seed, shuffle)
    assert _sums_differ_from_plain_ones(ledger)
    assert runs._compiled_per_run(ledger, kernels) is not None  # the kernel did run
    pd.testing.assert_frame_equal(
        runs.per_run(ledger), runs.per_run(ledger, use_kernel=False), check_exact=True
    )
    for spread in ("std", "var"):
        assert stats._compiled_moments(ledger, spread, kernels) is not None
        pd.testing.assert_frame_equal(
            stats.event_moments(ledger, spread),
            stats.event_moments(ledger, spread, use_kernel=False),
            check_exact=True,
        )


def test_ledgers_without_the_optional_columns(kernels):
    ledger = random_ledger(3).drop(columns=["reward", "asleep", "hours"])
    assert runs._compiled_per_run(ledger, kernels) is not None
    pd.testing.assert_frame_equal(
        runs.per_run(ledger), runs.per_run(ledger, use_kernel=False), check_exact=True
    )
    assert stats._compiled_moments(ledger, "std", kernels) is not None
    pd.testing.assert_frame_equal(
        stats.event_moments(ledger, "std"),
        stats.event_moments(ledger, "std", use_kernel=False),
        check_exact=True,
    )


@pytest.mark.parametrize(
    "change",
    [
        pytest.param(lambda d: d.assign(regret=d["regret"].where(d.index != 7)), id="nan"),
        pytest.param(
            lambda d: d.assign(cum_regret=d["cum_regret"].where(d.index != 3)), id="nan cum"
        ),
        pytest.param(lambda d: d.assign(reward=d["reward"].mask(d.index == 5, np.inf)), id="inf"),
        pytest.param(lambda d: d.assign(regret=d["regret"] * 1e305), id="overflow"),
        pytest.param(lambda d: d.assign(run=d["run"] * 10**8), id="sparse runs"),
        pytest.param(lambda d: d.assign(event=d["event"].astype(np.int16)), id="int16"),
        pytest.param(lambda d: d.assign(policy=d["policy"].astype(str)), id="str policy"),
        pytest.param(lambda d: d.set_axis(d.index % 50), id="repeated index"),
    ],
)
def test_what_the_kernel_cannot_do_exactly_falls_back_to_pandas(kernels, change):
    ledger = change(random_ledger(4))
    fast = runs._compiled_per_run(ledger, kernels)
    moments = stats._compiled_moments(ledger, "var", kernels)
    # each change stops the kernel of per_run, of event_moments, or both; where one
    # runs anyway (a NaN cum_regret is only read back), its bits are pandas' still
    assert fast is None or moments is None
    if ledger.index.is_unique:  # else pandas' idxmax names several rows: an error
        pd.testing.assert_frame_equal(
            runs.per_run(ledger), runs.per_run(ledger, use_kernel=False), check_exact=True
        )
    pd.testing.assert_frame_equal(
        stats.event_moments(ledger, "var"),
        stats.event_moments(ledger, "var", use_kernel=False),
        check_exact=True,
    )


def test_nan_cum_regret_is_read_back_as_pandas_does(kernels):
    ledger = random_ledger(5)
    last = ledger.groupby(["policy", "run"], observed=True)["event"].idxmax().to_numpy()
    ledger.loc[last[:3], "cum_regret"] = np.nan
    assert runs._compiled_per_run(ledger, kernels) is not None
    pd.testing.assert_frame_equal(
        runs.per_run(ledger), runs.per_run(ledger, use_kernel=False), check_exact=True
    )


def test_the_final_cum_regret_is_that_of_the_first_row_of_the_largest_event(kernels):
    ledger = random_ledger(8)
    last = ledger.groupby(["policy", "run"], observed=True)["event"].idxmax().to_numpy()
    again = ledger.loc[last].assign(cum_regret=-1.0)  # the same events, later or earlier
    ledger = pd.concat([ledger, again], ignore_index=True)
    ledger = ledger.sample(frac=1.0, random_state=8).reset_index(drop=True)
    assert runs._compiled_per_run(ledger, kernels) is not None
    table = runs.per_run(ledger)
    assert 0 < (table["final_cum_regret"] == -1.0).sum() < len(table)  # both orders met
    pd.testing.assert_frame_equal(table, runs.per_run(ledger, use_kernel=False), check_exact=True)


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("width", [0.25, 1.0, 3.0])
def test_outcome_counts_are_bincounts_bits(kernels, seed, width):
    ledger = random_ledger(seed)
    policy, policies = digest._codes(ledger["policy"])
    actor, actors = digest._codes(ledger["actor"])
    run = ledger["run"].to_numpy()
    keys = digest._Keys(
        policy, len(policies), run, int(run.min()), int(np.ptp(run)) + 1, actor, len(actors)
    )
    sums = {c: ledger[c].to_numpy(dtype=float) for c in ("reward", "cost", "asleep", "regret")}
    hours = ledger["hours"].to_numpy()
    fast = digest._compiled_counts(keys, hours, width, sums)
    slow = digest._numpy_counts(keys, hours, width, sums)
    assert fast is not None
    for a, b in zip(fast, slow, strict=True):
        if isinstance(a, dict):
            assert list(a) == list(b)
            assert all(np.array_equal(a[k], b[k].reshape(a[k].shape)) for k in a)
        else:
            assert a.dtype == b.dtype and np.array_equal(a, b)


def test_time_bins_are_numpys_floor_division(kernels):
    rng = np.random.default_rng(6)
    width = 0.1  # not a binary fraction: many hours fall a rounding from a boundary
    hours = np.concatenate(
        [
            rng.uniform(0, 1e4, 10_000),
            np.arange(2_000) * width,
            np.nextafter(np.arange(1, 2_000) * width, 0.0),
            np.array([0.0, -0.0, 5e-324, 2e8]),
        ]
    )
    out = np.empty(len(hours), dtype=np.int32)
    top = kernels.time_bins(hours, width, out)
    expected = (hours // width).astype(np.int64)
    assert np.array_equal(out, expected) and top == expected.max()
    assert kernels.time_bins(np.array([1.0, np.nan]), width, out[:2]) == -1
    assert kernels.time_bins(np.array([1.0, -0.5]), width, out[:2]) == -1
    assert kernels.time_bins(np.array([1.0, 1e15]), width, out[:2]) == -1  # past 2**31


def _digests_agree(a: digest.StudyDigest, b: digest.StudyDigest) -> None:
    for name in TABLES:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            pd.testing.assert_frame_equal(x, y, check_exact=True)
    assert a.bin_hours == b.bin_hours


@pytest.mark.slow
def test_a_real_studys_digest_is_the_pandas_codes_without_numba(kernels, tmp_path, monkeypatch):
    scenario = small_scenario(policies=[{"name": p} for p in POLICIES], runs=12)
    kept = run_study(scenario, tmp_path, jobs=1, keep=DIGEST_COLUMNS).take_kept()
    frame = frame_from_columns(kept)
    rows_per_run = len(frame) // 12
    monkeypatch.setattr(digest, "GROUP_ROWS", 5 * rows_per_run)  # 3 groups: moments combined
    with_kernel = digest_frame(frame)
    _digests_agree(read_digest(tmp_path), with_kernel)
    hide_numba(monkeypatch)
    runs._load_kernels.cache_clear()
    try:
        assert runs.compiled_kernels() is None
        _digests_agree(digest_frame(frame), with_kernel)
        _digests_agree(read_digest(tmp_path), with_kernel)
    finally:
        runs._load_kernels.cache_clear()


def test_a_kernel_that_fails_to_load_falls_back_with_a_warning(kernels, monkeypatch):
    from analysis import digest_kernel

    def broken() -> None:
        raise OSError("llvmlite: cannot load the shared library")

    ledger = random_ledger(7)
    monkeypatch.setattr(digest_kernel, "warm_up", broken)
    runs._load_kernels.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="without its compiled kernel.*cannot load"):
            table = runs.per_run(ledger)
        assert runs.compiled_kernels() is None
        pd.testing.assert_frame_equal(
            table, runs.per_run(ledger, use_kernel=False), check_exact=True
        )
    finally:
        runs._load_kernels.cache_clear()


@pytest.mark.slow
def test_a_process_without_numba_running_keeps_the_pandas_code():
    # starting Numba (~1 s of CPU) would cost `analyze` of a small ledger more than
    # the kernels save; a study's main process has it running already
    code = """
import sys
sys.path.insert(0, "tests")
from analysis import runs
from analysis_fixtures import make_ledger
runs.per_run(make_ledger())
print(runs.compiled_kernels(), "numba" in sys.modules)
"""
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["None", "False"]
