"""A block's tape, filled run by run, is the stack of each run's own tape, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario

from mission.engine import model as engine_model
from mission.engine.kernel import DecisionKernel
from mission.engine.model import EventArrays, RequestModel, block_tape, build_tape
from mission.world import run_seed, simulate_world


def stack_arrays(parts: list[EventArrays]) -> EventArrays:
    """The oracle: each run's tape stacked on a new leading axis."""
    return EventArrays(*(np.stack([getattr(p, f) for p in parts]) for f in EventArrays.__slots__))


@pytest.mark.parametrize("window", [None, 7], ids=["whole runs", "windows of 7 requests"])
def test_block_tape_is_the_stack_of_run_tapes(window, monkeypatch) -> None:
    # a long run's tape is read a window of requests at a time: the same bytes
    if window is not None:
        monkeypatch.setattr(engine_model, "TAPE_WINDOW", window)
    scenario = small_scenario(
        actors={"crew": 3, "ground": 2},
        clock={"duration_days": 0.5},
        context={"actor": ["stress", "loc_eva", "asleep", "is_crew", "time_awake"]},
    )
    model = RequestModel(scenario)
    worlds, types = [], []
    ticks = None
    for r in range(5):
        seed = run_seed(scenario.seed, r)
        world = simulate_world(scenario, seed)
        ticks, _, run_types = world.raised()
        worlds.append(world.histories())
        types.append(run_types)
    one_pass = block_tape(model, worlds, ticks, np.stack(types))
    assert window is None or len(ticks) > 3 * window
    stacked = stack_arrays(
        [build_tape(model, w, ticks, t) for w, t in zip(worlds, types, strict=True)]
    )
    for field in EventArrays.__slots__:
        got, want = getattr(one_pass, field), getattr(stacked, field)
        assert got.shape == want.shape and got.dtype == want.dtype, field
        assert np.ascontiguousarray(got).tobytes() == want.tobytes(), field


def test_kernel_proficiency_view_follows_the_flat_table() -> None:
    """``proficiency`` is (lanes, actors, subtasks) and sees every update."""
    model = RequestModel(small_scenario())
    kernel = DecisionKernel(model, 2, None)
    A, J = model.n_actors, model.n_subtasks
    base = np.ones((2, A))
    base[0, 1] = 3.0  # lane 0: actor 1 is best; lane 1: actor 0 (first of ties)
    kernel.decide(
        np.array([1, 0]), base, np.ones((2, A)), np.zeros((2, A, 4)), np.zeros((2, 2)), 0, 0.0
    )
    view = kernel.proficiency
    assert view.shape == (2, A, J)
    start = model.scenario.humans.proficiency_start
    step = model.scenario.humans.proficiency_step
    expected = np.full((2, A, J), start)
    expected[0, 1, 1] += step
    expected[1, 0, 0] += step
    np.testing.assert_array_equal(view, expected)
    assert kernel.best_counts[0, 1, 1] == 1 and kernel.best_counts[1, 0, 0] == 1
