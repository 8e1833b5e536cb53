"""KL-UCB's compiled kernel: the faults around it (no Numba, a broken load; the cache
faults of both kernels are in test_compiled.py). That its bits equal the numpy code's
and the reference's is in test_klucb.py."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from conftest import hide_numba
from test_klucb import setting

import policies.klucb as klucb

ROOT = Path(__file__).resolve().parents[1]
needs_numba = pytest.mark.skipif(
    importlib.util.find_spec("numba") is None, reason="Numba is not installed"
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
    with_kernel = klucb.KLLanes(setting(3), 6, 2.0, 2.5, 10)
    hide_numba(monkeypatch)
    klucb.compiled_kernels.cache_clear()
    try:
        without = klucb.KLLanes(setting(3), 6, 2.0, 2.5, 10)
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
            lanes = klucb.KLLanes(setting(3), 4, 2.0, 2.5, 10)
        assert lanes.kernels is None
        assert len(_decisions(lanes, steps=20)) == 20
    finally:
        klucb.compiled_kernels.cache_clear()
