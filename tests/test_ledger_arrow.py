"""The Arrow ledger formatter (mission/ledger_text.py) writes the bytes pandas and Python write."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from analysis.contract import FLOAT_FORMAT
from mission import ledger
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from tests.conftest import small_scenario

ledger_text = pytest.importorskip("mission.ledger_text")

POLICIES = [{"name": "random"}, {"name": "informed_static"}, {"name": "klempucb"}]


def _texts(values: np.ndarray) -> list[str]:
    text, where, _ = ledger_text.float_texts(values)
    texts = [text[int(w)].as_py() for w in where]
    assert all(t.endswith(",") for t in texts)
    return [t[:-1] for t in texts]


@settings(max_examples=100, deadline=None)
@example([0.0, -0.0, 1e-5, 1e-4, 9999999999.5, 9999999999.4, 0.5, 1e10, 1e16, 1e100, 5e-324])
@example([float("nan"), float("inf"), -float("inf"), 1.7976931348623157e308, 2.5e-300])
@given(st.lists(st.floats(), min_size=1, max_size=60))
def test_numpy_float_text_is_percent_10g(values):
    array = np.asarray(values, dtype=np.float64)
    assert _texts(array) == [FLOAT_FORMAT % v for v in values]


@pytest.mark.parametrize(
    "n", [20_000, pytest.param(1_000_000, marks=pytest.mark.slow)], ids=["20k", "1M"]
)
def test_numpy_float_text_on_random_bit_patterns_and_near_ties(n):
    # every double is a bit pattern; ties (x.xxxxxxxxx5 exactly at ten digits) and
    # their neighbours are where a rounding in numpy could go the wrong way
    rng = np.random.default_rng(16)
    bits = rng.integers(0, 2**64, n, dtype=np.uint64).view(np.float64)
    ties = (rng.integers(10**9, 10**10, n // 10) + 0.5) * 10.0 ** rng.integers(-15, 25, n // 10)
    powers = 10.0 ** np.arange(-20, 32)
    near = np.concatenate([np.nextafter(powers, 0), powers, np.nextafter(powers, np.inf)])
    for values in (bits, ties, np.nextafter(ties, 0), np.nextafter(ties, np.inf), near):
        assert _texts(values) == [FLOAT_FORMAT % v for v in values.tolist()]


# floats as a ledger holds them: ordinary, integral, tiny, huge, signed zeros, repeats
ledger_floats = st.one_of(
    st.floats(allow_nan=False, allow_infinity=False),
    st.integers(-(10**12), 10**12).map(float),
    st.sampled_from([0.0, -0.0, 1.0, 0.5, 1e-300, -1e300, 0.1 + 0.2, 100.0, 1e-5]),
    st.floats(-1e6, 1e6).map(lambda v: round(v, 3)),
)


@st.composite
def frames(draw):
    n = draw(st.integers(1, 30))
    floats = hnp.arrays(np.float64, n, elements=ledger_floats)
    pool = draw(floats)  # repeated values: columns drawing from one small pool
    labels = ("Hab-1", "Earth_2", "a.b")
    return {
        "run": draw(hnp.arrays(np.int64, n, elements=st.integers(-(2**62), 2**62))),
        "policy": draw(hnp.arrays(np.int64, n, elements=st.integers(0, 2))),
        "tick": draw(floats),
        "asleep": draw(hnp.arrays(np.bool_, n)),
        "reward": pool,
        "observed_reward": pool.copy(),
        "regret": pool[draw(hnp.arrays(np.intp, n, elements=st.integers(0, n - 1)))],
        "z_season": draw(floats),
        "_labels": {"policy": labels},
    }


@settings(max_examples=40, deadline=None)
@given(frames())
@pytest.mark.slow
def test_random_ledger_frames_give_pandas_bytes_in_both_engines(columns):
    reference = ledger.to_csv_text(columns, header=False)
    assert ledger.LedgerFormatter(engine="arrow").rows(columns) == reference
    assert ledger.LedgerFormatter(engine="python").rows(columns) == reference


def test_nan_and_infinity_are_written_alike_by_both_engines():
    # no ledger column holds them (pandas would write "" for NaN): the engines agree
    columns = {"reward": np.array([np.nan, np.inf, -np.inf, 1.0]), "_labels": {}}
    arrow = ledger.LedgerFormatter(engine="arrow").rows(columns)
    assert arrow == ledger.LedgerFormatter(engine="python").rows(columns) == "nan\ninf\n-inf\n1\n"


def test_real_runs_in_both_engines_are_identical_with_reuse_and_read_back():
    scenario = small_scenario(policies=POLICIES, runs=3)
    results = run_block(scenario, [0, 1, 2], RequestModel(scenario))
    arrow, python = ledger.LedgerFormatter("arrow"), ledger.LedgerFormatter("python")
    keep = ("run", "policy", "event", "hours", "asleep", "reward", "regret", "cum_regret")
    for result in (*results, results[0]):  # a worker's formatter, reusing shared columns
        a_text, a_kept = arrow.rows_and_read_back(result.columns, keep)
        p_text, p_kept = python.rows_and_read_back(result.columns, keep)
        assert a_text == p_text == ledger.to_csv_text(result.columns, header=False).encode()
        assert list(a_kept) == list(p_kept) == list(keep)
        for k in keep:
            a, p = a_kept[k], p_kept[k]
            if isinstance(a, tuple):
                assert a[1] == p[1]
                a, p = a[0], p[0]
            np.testing.assert_array_equal(a, p)
            assert np.asarray(a).dtype == np.asarray(p).dtype


def test_a_label_with_a_comma_or_quote_is_written_as_the_python_engine_writes_it():
    # pyarrow refuses to write such a field unquoted; the name never passes validate
    # (docs/ledger.md, Names) and the Python formatter never quoted it either, so the
    # Arrow formatter hands the run to the Python one instead of failing
    columns = {
        "actor": np.array([0, 1, 0]),
        "reward": np.array([0.25, -0.0, 3.0]),
        "_labels": {"actor": ("Hab,1", 'say "hi"')},
    }
    text = ledger.LedgerFormatter(engine="arrow").rows(columns)
    assert text == ledger.LedgerFormatter(engine="python").rows(columns)
    assert text == 'Hab,1,0.25\nsay "hi",-0\nHab,1,3\n'


def test_an_empty_run_is_empty_text():
    columns = {"run": np.zeros(0, dtype=np.int64), "reward": np.zeros(0), "_labels": {}}
    assert ledger.LedgerFormatter(engine="arrow").rows_bytes(columns) == b""
    assert ledger.LedgerFormatter(engine="python").rows_bytes(columns) == b""


def test_an_unknown_engine_is_refused():
    with pytest.raises(ValueError, match="engine 'fast'"):
        ledger.LedgerFormatter(engine="fast")


def test_without_pyarrow_the_python_engine_writes_the_same_bytes(monkeypatch):
    scenario = small_scenario(policies=POLICIES, runs=1)
    columns = run_block(scenario, [0], RequestModel(scenario))[0].columns
    fast = ledger.LedgerFormatter().rows_bytes(columns)
    monkeypatch.setattr(ledger, "ledger_text", None)  # as when the import failed
    formatter = ledger.LedgerFormatter()
    assert formatter.engine == "python"
    assert formatter.rows_bytes(columns) == fast
    with pytest.raises(ValueError, match="engine 'arrow' is not available"):
        ledger.LedgerFormatter(engine="arrow")


def test_the_parsed_values_are_what_read_csv_makes_of_the_texts():
    # the kept columns of a study are these values instead of its ledger read back
    rng = np.random.default_rng(7)
    bits = rng.integers(0, 2**64, 20_000, dtype=np.uint64).view(np.float64)
    spread = 10.0 ** rng.uniform(-14, 33, 20_000) * rng.choice([-1, 1], 20_000)
    ties = (rng.integers(10**9, 10**10, 2000) + 0.5) * 10.0 ** rng.integers(-15, 25, 2000)
    special = np.array([0.0, -0.0, 1e-5, 0.5, 1e22, 1e23, 5e-324, np.inf, -np.inf])
    values = np.concatenate([bits[np.isfinite(bits)], spread, ties, special])
    text, where, parsed = ledger_text.float_texts(values)
    lines = "".join(text[int(w)].as_py()[:-1] + "\n" for w in where)
    import io

    import pandas as pd

    read = pd.read_csv(io.StringIO(lines), header=None, dtype=np.float64).iloc[:, 0].to_numpy()
    np.testing.assert_array_equal(parsed.view(np.int64), read.view(np.int64))


def test_large_texts_and_many_chunks_write_the_same_bytes(monkeypatch):
    scenario = small_scenario(policies=POLICIES, runs=2)
    results = run_block(scenario, [0, 1], RequestModel(scenario))
    expected = [ledger.to_csv_text(r.columns, header=False).encode() for r in results]
    monkeypatch.setattr(ledger_text, "LARGE", 1000)  # 64-bit offsets from 1000 bytes on
    monkeypatch.setattr(ledger_text, "CHUNK_ROWS", 7)  # and a take every seven rows
    formatter = ledger.LedgerFormatter("arrow")
    assert [formatter.rows_bytes(r.columns) for r in results] == expected
