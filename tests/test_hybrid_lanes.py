"""The feature-major hybrid LinUCB lanes give the lane-major lanes' numbers, bit for bit."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest
from conftest import hide_numba

import policies.hybrid_lanes as hybrid_lanes
from policies.base import Setting
from policies.hybrid_lanes import FeatureMajorHybridLanes, fits
from policies.linucb import HybridLanes, LinUCBHybrid

needs_numba = pytest.mark.skipif(
    importlib.util.find_spec("numba") is None, reason="Numba is not installed"
)

ACTOR_FEATURES = ("time_awake", "time_in_location", "time_since_food", "stress", "asleep")


def _setting(n: int, k: int, d: int) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0", "s1", "s2"),
        shared_features=("season", "light")[:k],
        actor_features=ACTOR_FEATURES[:d],
        knowledge={},
    )


@pytest.mark.parametrize(
    ("R", "n", "k", "d", "intercept"),
    [
        (7, 4, 2, 4, False),
        (1, 4, 2, 4, False),
        (5, 20, 2, 4, True),
        (3, 3, 1, 5, False),
        (4, 2, 0, 3, True),
        (6, 1, 2, 1, False),
    ],
)
def test_same_bits_as_lane_major(R: int, n: int, k: int, d: int, intercept: bool) -> None:
    setting = _setting(n, k, d)
    old = HybridLanes(setting, R, 0.7, intercept)
    new = FeatureMajorHybridLanes(setting, R, 0.7, intercept)
    rng = np.random.default_rng(R * 100 + n)
    for e in range(300):
        subtasks = rng.integers(3, size=R)
        z = rng.random((R, k))
        # wide magnitudes and exact zeros: rounding differences would show
        contexts = rng.random((R, n, d)) * 10.0 ** rng.integers(-3, 4, size=(R, n, d))
        contexts[rng.random((R, n, d)) < 0.1] = 0.0
        available = rng.random((R, n)) < 0.8 if e % 3 else None
        if available is not None:
            available[:, 0] = True
        a_old, _ = old.select_lanes(subtasks, z, contexts, e, 0.0, available)
        a_new, _ = new.select_lanes(subtasks, z, contexts, e, 0.0, available)
        np.testing.assert_array_equal(a_new, a_old)
        assert old.last_scores.tobytes() == new.last_scores.tobytes()
        rewards = rng.normal(size=R)
        old.update_lanes(subtasks, z, contexts, a_old, rewards)
        new.update_lanes(subtasks, z, contexts, a_new, rewards)
    assert np.moveaxis(new.Ainv, (0, 1), (-2, -1)).reshape(old.Ainv.shape).tobytes() == (
        old.Ainv.tobytes()
    )


def test_long_sums_keep_the_lane_major_layout() -> None:
    """Eight or more terms: numpy's sum order then depends on the axis, so no swap."""
    assert fits(7, 2) and not fits(8, 2) and not fits(4, 8)
    rng = [np.random.default_rng(0)]
    assert isinstance(LinUCBHybrid().lanes([_setting(3, 2, 4)], rng), FeatureMajorHybridLanes)
    wide = _setting(3, 2, 4)
    wide = Setting(
        **{f: getattr(wide, f) for f in Setting.__slots__ if f != "actor_features"},
        actor_features=tuple(f"f{i}" for i in range(8)),
    )
    assert isinstance(LinUCBHybrid().lanes([wide], rng), HybridLanes)


@pytest.mark.parametrize("lanes", [HybridLanes, FeatureMajorHybridLanes])
@pytest.mark.parametrize("lam", [0.25, 1.0, 4.0])
def test_ridge_strength_known_answer_before_any_update(lanes, lam: float) -> None:
    # with A0 = lambda I and A_a = lambda I, nothing learnt: the mean is 0 and the
    # variance term is (|z|^2 + |x|^2) / lambda, so the score is alpha * that ** 0.5
    setting = _setting(3, 2, 4)
    lane = lanes(setting, 2, 0.7, False, lam)
    z = np.array([[0.5, -1.0], [2.0, 0.0]])
    contexts = np.arange(24, dtype=float).reshape(2, 3, 4) / 10.0
    scores = lane.scores(np.array([0, 2]), z, contexts)
    expected = 0.7 * np.sqrt(((z**2).sum(-1)[:, None] + (contexts**2).sum(-1)) / lam)
    np.testing.assert_allclose(scores, expected, rtol=1e-12)


def test_both_layouts_agree_bit_for_bit_with_another_ridge() -> None:
    setting = _setting(4, 2, 4)
    old = HybridLanes(setting, 5, 0.7, True, 3.0)
    new = FeatureMajorHybridLanes(setting, 5, 0.7, True, 3.0)
    rng = np.random.default_rng(11)
    for e in range(100):
        subtasks = rng.integers(3, size=5)
        z = rng.random((5, 2))
        contexts = rng.random((5, 4, 4))
        a_old, _ = old.select_lanes(subtasks, z, contexts, e, 0.0)
        a_new, _ = new.select_lanes(subtasks, z, contexts, e, 0.0)
        np.testing.assert_array_equal(a_new, a_old)
        assert old.last_scores.tobytes() == new.last_scores.tobytes()
        rewards = rng.normal(size=5)
        old.update_lanes(subtasks, z, contexts, a_old, rewards)
        new.update_lanes(subtasks, z, contexts, a_new, rewards)


def test_the_hybrid_policy_hands_its_ridge_to_its_lanes() -> None:
    policy = LinUCBHybrid(lambda_=2.5)
    lanes = policy.lanes([_setting(3, 2, 4)], [np.random.default_rng(0)])
    assert float(lanes.A0inv.max()) == 1 / 2.5 and float(lanes.Ainv.max()) == 1 / 2.5


def _steps(lanes: FeatureMajorHybridLanes, k: int, d: int, seed: int, steps: int = 200):
    """Scores and choices of ``steps`` requests with wide magnitudes, zeros and masks."""
    R, n = len(lanes.rr), lanes.n
    rng = np.random.default_rng(seed)
    seen = []
    for e in range(steps):
        subtasks = rng.integers(3, size=R)
        z = rng.random((R, k)) * 10.0 ** rng.integers(-2, 3, size=(R, k))
        contexts = rng.random((R, n, d)) * 10.0 ** rng.integers(-3, 4, size=(R, n, d))
        contexts[rng.random((R, n, d)) < 0.1] = 0.0
        available = rng.random((R, n)) < 0.8 if e % 3 else None
        if available is not None:
            available[:, 0] = True
        actors, _ = lanes.select_lanes(subtasks, z, contexts, e, 0.0, available)
        seen.append((actors.tolist(), lanes.last_scores.tobytes()))
        lanes.update_lanes(subtasks, z, contexts, actors, rng.normal(size=R) * 3.0)
    return seen


@needs_numba
@pytest.mark.parametrize(
    ("R", "n", "k", "d", "intercept"),
    [(40, 20, 2, 4, False), (3, 4, 2, 5, True), (5, 3, 1, 4, False), (2, 1, 1, 1, True)],
)
def test_the_kernel_gives_the_numpy_codes_bits(R: int, n: int, k: int, d: int, intercept) -> None:
    setting = _setting(n, k, d)
    compiled = FeatureMajorHybridLanes(setting, R, 0.7, intercept, 0.5)
    plain = FeatureMajorHybridLanes(setting, R, 0.7, intercept, 0.5, use_kernel=False)
    assert compiled.kernels is not None and plain.kernels is None
    assert _steps(compiled, k, d, R + n) == _steps(plain, k, d, R + n)
    assert compiled._cells.tobytes() == plain._cells.tobytes()
    assert compiled._bandits.tobytes() == plain._bandits.tobytes()


def test_sizes_without_a_closed_form_inverse_run_the_numpy_code() -> None:
    assert FeatureMajorHybridLanes(_setting(3, 0, 4), 2, 1.0, True).kernels is None
    assert not hybrid_lanes.compiled_sizes(4, 3) and not hybrid_lanes.compiled_sizes(0, 2)


def test_without_numba_the_numpy_code_runs_with_the_same_choices(monkeypatch) -> None:
    with_kernel = FeatureMajorHybridLanes(_setting(4, 2, 4), 6, 1.0, True)
    hide_numba(monkeypatch)
    hybrid_lanes.compiled_kernels.cache_clear()
    try:
        without = FeatureMajorHybridLanes(_setting(4, 2, 4), 6, 1.0, True)
        assert without.kernels is None
        assert _steps(without, 2, 4, 3, 60) == _steps(with_kernel, 2, 4, 3, 60)
    finally:
        hybrid_lanes.compiled_kernels.cache_clear()
