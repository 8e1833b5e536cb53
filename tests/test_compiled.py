"""The compiled kernels' cache faults (policies/compiled.py), for each kernel: a damaged
cache is rebuilt, no writable cache place compiles in memory, with the same results.

Each case runs in a fresh interpreter (Numba's caches live per process), with warnings
as errors: a fallback to the numpy code would fail the test, not pass it silently."""

from __future__ import annotations

import concurrent.futures as cf
import importlib.util
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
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
        "digest_kernel",
        """
        import sys
        sys.path.insert(0, "tests")
        from mission.engine.kernel import compiled_kernels
        from analysis import runs
        compiled_kernels()  # Numba running, as in a study's main process
        from test_compiled import digest_ledger
        assert runs.compiled_kernels() is not None
        print(repr(runs.per_run(digest_ledger())["regret_sum"].tolist()))
        """,
        repr(per_run(digest_ledger(), use_kernel=False)["regret_sum"].tolist()),
        id="digest",
    ),
]


def _python(code: str, env: dict[str, str]) -> subprocess.CompletedProcess:
    # the cache's place comes from XDG_CACHE_HOME (policies/compiled.py), never from a
    # NUMBA_CACHE_DIR of the shell that runs the tests
    inherited = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    return subprocess.run(
        [sys.executable, "-W", "error::RuntimeWarning", "-c", textwrap.dedent(code)],
        cwd=ROOT,
        env={**inherited, "PYTHONPATH": str(ROOT), **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


def _cache_files(home: Path) -> list[Path]:
    return [p for p in (home / "mission-sim" / "numba").rglob("*") if p.suffix in (".nbi", ".nbc")]


GARBAGE = b"\x80\x04 not a pickle"  # a truncated write, or another Numba's files

IN_MEMORY = """
import numba.core.caching as caching
caching.CacheImpl._locator_classes = []  # what a read-only install and home leave
"""


@dataclass
class Damaged:
    found: list[Path]  # the first compile's cache files, overwritten with GARBAGE
    again: subprocess.CompletedProcess  # the code run on them
    rebuilt: list[Path]  # the kernel's cache files after that
    reloaded: subprocess.CompletedProcess  # the code run once more


def _damage_and_rerun(module: str, code: str, first_home: Path, home: Path) -> Damaged:
    shutil.copytree(first_home, home)  # the first compile's folder stays intact for its test
    found = _cache_files(home)
    for path in found:
        path.write_bytes(GARBAGE)
    env = {"XDG_CACHE_HOME": str(home)}
    again = _python(code, env)
    rebuilt = [p for p in _cache_files(home) if module in p.name]
    return Damaged(found, again, rebuilt, _python(code, env))


@pytest.fixture(scope="module")
def compiled(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[str, str], cf.Future]:
    """Every kernel's subprocesses, run two at a time, by (kernel module, case).

    A fresh compile is most of these tests' time (seconds per kernel), and the test
    process only waits for it: on both cores, the cases take half the wall time. Each
    kernel is compiled afresh into an empty user cache folder once ("first"); that
    folder is what two tests need (where the cache went; a cache to damage, in a copy).
    """
    pool = cf.ThreadPoolExecutor(max_workers=2)
    cases: dict[tuple[str, str], cf.Future] = {}
    for param in KERNELS:
        module, code, _ = param.values
        home = tmp_path_factory.mktemp(f"first-{module}")
        cases[module, "first"] = pool.submit(
            lambda c=code, h=home: (h, _python(c, {"XDG_CACHE_HOME": str(h)}))
        )
    for param in KERNELS:
        module, code, _ = param.values
        memory_home = tmp_path_factory.mktemp(f"memory-{module}")
        cases[module, "in memory"] = pool.submit(
            lambda c=code, h=memory_home: (
                h,
                _python(IN_MEMORY + textwrap.dedent(c), {"XDG_CACHE_HOME": str(h)}),
            )
        )
    for param in KERNELS:
        module, code, _ = param.values
        damaged_home = tmp_path_factory.mktemp(f"damaged-{module}") / "home"
        cases[module, "damaged"] = pool.submit(
            lambda m=module, c=code, f=cases[module, "first"], d=damaged_home: (
                f.result()[1],
                _damage_and_rerun(m, c, f.result()[0], d),
            )
        )
    yield cases
    pool.shutdown(wait=True, cancel_futures=True)


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_the_cache_goes_to_the_user_cache_folder(
    compiled: dict, module: str, code: str, want: str
) -> None:
    """Not beside the installed module: pip would leave those files behind."""
    home, first = compiled[module, "first"].result()
    assert first.returncode == 0, first.stderr
    assert first.stdout.strip() == want
    cached = [p for p in _cache_files(home) if p.suffix == ".nbi"]
    assert any(module in p.name for p in cached), cached


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_a_damaged_cache_is_rebuilt(compiled: dict, module: str, code: str, want: str) -> None:
    first, damaged = compiled[module, "damaged"].result()
    assert first.returncode == 0, first.stderr
    assert any(module in p.name for p in damaged.found), "the kernels were not cached"
    assert damaged.again.returncode == 0, damaged.again.stderr  # no warning: warnings are errors
    assert damaged.again.stdout == first.stdout
    # the damaged files were where the cache is looked for, and were written anew
    assert damaged.rebuilt and all(p.read_bytes() != GARBAGE for p in damaged.rebuilt)
    assert damaged.reloaded.stdout == first.stdout  # and the rebuilt cache loads


@pytest.mark.parametrize(("module", "code", "want"), KERNELS)
def test_no_writable_cache_place_compiles_in_memory(
    compiled: dict, module: str, code: str, want: str
) -> None:
    home, done = compiled[module, "in memory"].result()
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == want
    assert not _cache_files(home), "a cache was written"
