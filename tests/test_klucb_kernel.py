"""KL-UCB's compiled kernel: the faults around it (no Numba, a broken load; the cache
faults of both kernels are in test_compiled.py). That its bits equal the numpy code's
and the reference's is in test_klucb.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import policies.klucb as klucb
from policies.base import Setting

ROOT = Path(__file__).resolve().parents[1]
needs_numba = pytest.mark.skipif(
    importlib.util.find_spec("numba") is None, reason="Numba is not installed"
)


def _setting(n: int = 3) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0", "s1"),
        shared_features=("z0",),
        actor_features=("x0",),
    )


def _decisions(lanes: klucb.KLLanes, seed: int = 5, steps: int = 120) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    R = len(lanes.rr)
    chosen = []
    for _ in range(steps):
        j = rng.integers(0, 2, R)
        actors, _ = lanes.select_lanes(j, None, None, 0, 0.0, None)
        lanes.update_lanes(j, None, None, actors, rng.uniform(0.0, 2.5, R))
        chosen.append(actors.copy())
    return chosen


def test_without_numba_the_numpy_code_runs_with_the_same_decisions(monkeypatch) -> None:
    real_find_spec = importlib.util.find_spec

    def no_numba(name: str, *args):
        return None if name == "numba" else real_find_spec(name, *args)

    with_kernel = klucb.KLLanes(_setting(), 6, 2.0, 2.5, 10)
    monkeypatch.setattr(importlib.util, "find_spec", no_numba)
    klucb.compiled_kernels.cache_clear()
    try:
        without = klucb.KLLanes(_setting(), 6, 2.0, 2.5, 10)
        assert without.kernels is None
        assert np.array_equal(_decisions(without), _decisions(with_kernel))
        assert np.array_equal(without.mu, with_kernel.mu, equal_nan=True)
    finally:
        klucb.compiled_kernels.cache_clear()


@needs_numba
def test_a_kernel_that_fails_to_load_falls_back_with_a_warning(monkeypatch) -> None:
    from policies import klucb_kernel

    def broken() -> None:
        raise OSError("llvmlite: cannot load the shared library")

    monkeypatch.setattr(klucb_kernel, "warm_up", broken)
    klucb.compiled_kernels.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="without its compiled kernel.*cannot load"):
            lanes = klucb.KLLanes(_setting(), 4, 2.0, 2.5, 10)
        assert lanes.kernels is None
        assert len(_decisions(lanes, steps=20)) == 20
    finally:
        klucb.compiled_kernels.cache_clear()
