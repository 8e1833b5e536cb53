"""The feature-major hybrid LinUCB lanes give the lane-major lanes' numbers, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from policies.base import Setting
from policies.hybrid_lanes import FeatureMajorHybridLanes, fits
from policies.linucb import HybridLanes, LinUCBHybrid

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
