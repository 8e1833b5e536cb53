"""The compiled kernels' cache faults (policies/compiled.py), for each kernel: a damaged
cache is rebuilt, no writable cache place compiles in memory, with the same results.

Each case runs in a fresh interpreter (Numba's caches live per process), with warnings
as errors: a fallback to the numpy code would fail the test, not pass it silently."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from test_decide_kernel import oracle_digest
from test_hybrid_lanes import _setting, _steps

from analysis.runs import per_run
from policies.hybrid_lanes import FeatureMajorHybridLanes as HYBRID
from policies.klucb import kl_upper_bounds

ROOT = Path(__file__).resolve().parents[1]
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(importlib.util.find_spec("numba") is None, reason="no Numba"),
]

P, V = [0.25, 0.75, 0.0], [0.0, 1.0, 2.0]


def digest_ledger() -> pd.DataFrame:
    """A tiny ledger whose regret sums need Kahan's compensation to come out as pandas'."""
    frame = {"run": [0, 0, 0, 0], "event": [0, 0, 1, 2], "regret": [1e16, 0.5, 1.0, 1.0]}
    frame = pd.DataFrame(frame).astype({"run": "int32", "event": "int32"})
    return frame.assign(policy=pd.Categorical(["a", "b", "a", "a"]))


#: (kernel module, code that needs it and prints a result, that result by the numpy code)
KERNELS = [
    pytest.param(
        "klucb_kernel",
        f"""
        import numpy as np
        from policies.klucb import compiled_kernels, kl_upper_bound
        assert compiled_kernels() is not None
        print(repr(kl_upper_bound(np.array({P}), np.array({V}), 0.3)))
        """,
        repr(float(kl_upper_bounds(np.array([P]), np.array(V), 0.3, use_kernel=False)[0][0])),
        id="klucb",
    ),
    pytest.param(
        "hybrid_kernel",
        """
        import sys
        sys.path.insert(0, "tests")
        from policies.hybrid_lanes import FeatureMajorHybridLanes
        from test_hybrid_lanes import _setting, _steps
        lanes = FeatureMajorHybridLanes(_setting(3, 2, 4), 2, 1.0, True)
        assert lanes.kernels is not None
        print(repr(_steps(lanes, 2, 4, 0, 20)))
        """,
        repr(_steps(HYBRID(_setting(3, 2, 4), 2, 1.0, True, use_kernel=False), 2, 4, 0, 20)),
        id="hybrid",
    ),
    pytest.param(
        "decide_kernel",
        """
        import sys
        sys.path.insert(0, "tests")
        from test_decide_kernel import oracle_digest
        print(oracle_digest(True))
        """,
        oracle_digest(False),
        id="decide",
    ),
    pytest.param(
        "ledger_text_kernel",
        """
        import numpy as np
        from mission import ledger_text
        kernels = ledger_text.compiled_kernels()
        assert kernels is not None
        fields = ledger_text.float_fields({"x": np.array([0.1, 2.5e-7, -3.0, 0.1])}, ["x"], kernels)
        print(ledger_text.rows_text(list(fields.values()), kernels))
        """,
        repr(b"0.1\n2.5e-07\n-3\n0.1\n"),
        id="ledger_text",
    ),
    pytest.param(
        "digest_kernel",
        """
        import sys
        sys.path.insert(0, "tests")
        from mission import ledger_text
        from analysis import runs
        ledger_text.compiled_kernels()  # Numba running, as in a study's main process
        from test_compiled import digest_ledger
        assert runs.compiled_kernels() is not None
        print(repr(runs.per_run(digest_ledger())["regret_sum"].tolist()))
        """,
        repr(per_run(digest_ledger(), use_kernel=False)["regret_sum"].tolist()),
        id="digest",
    ),
]


def _python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env={**os.environ, "PYTHONPATH": str(ROOT), **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_a_damaged_cache_is_rebuilt(tmp_path: Path, module: str, code: str, want: str) -> None:
    env = {"NUMBA_CACHE_DIR": str(tmp_path)}
    first = _python(code, env)
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == want
    files = [p for p in tmp_path.rglob("*") if p.suffix in (".nbi", ".nbc")]
    assert any(module in p.name for p in files), "the kernels were not cached"
    for path in files:  # a truncated write, or another Numba's files
        path.write_bytes(b"\x80\x04 not a pickle")
    again = _python(code, env)
    assert again.returncode == 0, again.stderr  # no warning: warnings are errors
    assert again.stdout == first.stdout
    assert _python(code, env).stdout == first.stdout  # and the rebuilt cache loads


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_no_writable_cache_place_compiles_in_memory(module: str, code: str, want: str) -> None:
    done = _python(
        textwrap.dedent("""
            import numba.core.caching as caching
            caching.CacheImpl._locator_classes = []  # what a read-only install and home leave
        """)
        + textwrap.dedent(code),
        {},
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == want


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_the_cache_goes_to_the_user_cache_folder(
    tmp_path: Path, module: str, code: str, want: str
) -> None:
    """Not beside the installed module: pip would leave those files behind."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    done = subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env={**env, "PYTHONPATH": str(ROOT), "XDG_CACHE_HOME": str(tmp_path)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == want
    cached = list((tmp_path / "mission-sim" / "numba").rglob("*.nbi"))
    assert any(module in p.name for p in cached), cached
