"""The decision kernel: one request in R lanes, with an availability mask."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario

from mission.engine.kernel import DecisionKernel, OnlineDecisions
from mission.engine.lockstep import replay
from mission.engine.model import EventArrays, RequestModel
from policies.base import BaseSelector, Decision, PolicyError
from policies.lanes import ScalarLanes


class Always(BaseSelector):
    """Chooses one fixed actor."""

    def __init__(self, actor: int):
        self.actor = actor

    def select(self, request):
        return Decision(self.actor)


class Rotate(BaseSelector):
    """Chooses the free actors in turn, by event."""

    def select(self, request):
        free = np.flatnonzero(request.available)
        return Decision(int(free[request.event % len(free)]))


def _tape(base: np.ndarray, cost: np.ndarray, context: np.ndarray, z: np.ndarray) -> EventArrays:
    """One request per lane as a tape ``(R, 1, ...)`` (only what ``records`` reads)."""
    R, A = base.shape
    codes = np.zeros((R, 1, A), dtype=np.int64)
    return EventArrays(
        z[:, None],
        z[:, None],
        codes,
        np.zeros((R, 1, A, 4)),
        base[:, None],
        cost[:, None],
        codes == 1,
        context[:, None],
    )


def _request(rng: np.random.Generator, model: RequestModel, R: int):
    A, d = model.n_actors, len(model.actor_features)
    base = rng.uniform(0.5, 3.0, size=(R, A))
    cost = rng.uniform(1.0, 10.0, size=(R, A))
    context = np.zeros((R, A, d))
    z = np.zeros((R, len(model.shared_index)))
    return base, cost, context, z


def test_oracle_and_choice_stay_among_the_available_actors():
    model = RequestModel(small_scenario(subtasks=2))
    rng = np.random.default_rng(3)
    base, cost, context, z = _request(rng, model, 2)
    rewards = base / cost  # proficiency starts at 1
    # lane 0 may not ask its best actor; lane 1 may ask only its worst
    available = np.ones((2, model.n_actors), dtype=bool)
    available[0, rewards[0].argmax()] = False
    available[1] = False
    available[1, rewards[1].argmin()] = True
    kernel = DecisionKernel(model, 2, None)
    actors = kernel.decide(np.array([0, 1]), base, cost, context, z, 0, 0.0, None, available)
    masked = np.where(available, rewards, -np.inf)
    np.testing.assert_array_equal(actors, masked.argmax(axis=1))
    assert actors[1] == rewards[1].argmin()
    records = kernel.records(_tape(base, cost, context, z))
    np.testing.assert_array_equal(records["oracle_reward"][:, 0], masked.max(axis=1))
    np.testing.assert_array_equal(records["oracle_actor"][:, 0], actors)


def test_each_lane_is_the_same_as_that_lane_alone():
    model = RequestModel(small_scenario(subtasks=2))
    rng = np.random.default_rng(5)
    R, E = 3, 20
    requests = [_request(rng, model, R) for _ in range(E)]
    types = rng.integers(0, 2, size=(E, R))
    masks = rng.random((E, R, model.n_actors)) < 0.7
    masks[:, :, 0] = True  # some actor is always free

    def run(lanes: list[int]) -> DecisionKernel:
        selectors = [Rotate() for _ in lanes]
        kernel = DecisionKernel(model, len(lanes), ScalarLanes.bound(selectors, model.n_actors))
        for e, (base, cost, context, z) in enumerate(requests):
            kernel.decide(
                types[e, lanes],
                base[lanes],
                cost[lanes],
                context[lanes],
                z[lanes],
                e,
                0.0,
                None,
                masks[e][lanes],
            )
        return kernel

    together = run([0, 1, 2])
    for lane in range(R):
        alone = run([lane])
        np.testing.assert_array_equal(together.proficiency[lane], alone.proficiency[0])
        np.testing.assert_array_equal(together.best_counts[lane], alone.best_counts[0])
    assert (together.proficiency[:, 1:] > 1.0).any()  # the masks moved the choices about


def test_a_busy_actor_chosen_is_refused_with_the_run_and_event():
    model = RequestModel(small_scenario(subtasks=2))
    base, cost, context, z = _request(np.random.default_rng(1), model, 1)
    available = np.ones((1, model.n_actors), dtype=bool)
    available[0, 2] = False
    lanes = ScalarLanes.bound([Always(2)], model.n_actors)
    kernel = DecisionKernel(model, 1, lanes, label="stubborn", runs=[17])
    with pytest.raises(PolicyError, match=r"'stubborn' returned .* at event 4 of run 17"):
        kernel.decide(np.array([0]), base, cost, context, z, 4, 0.0, None, available)


class Answers:
    """Native lanes (their answers checked by the kernel, not by ``ScalarLanes``) that
    give ``answer`` at every request."""

    def __init__(self, answer):
        self.answer = answer

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        return self.answer

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        pass


def _answer(actors, probabilities=None):
    probabilities = np.full(len(actors), 0.5) if probabilities is None else probabilities
    return np.asarray(actors), np.asarray(probabilities)


@pytest.mark.parametrize(
    "bad",
    [
        _answer([0, 1, 4]),  # actor 4 of 4
        _answer([0, -1, 2]),
        _answer([2, 2, 2]),  # actor 2 is busy in the last lane
        _answer([0, 0, 0], [0.5, np.nan, 0.5]),
        _answer([0, 0, 0], [0.5, 0.0, 0.5]),
        _answer([0, 0, 0], [0.5, 0.5, 1.5]),
        _answer([0, 0, 0], [np.inf, 0.5, 0.5]),
        _answer([0, 0]),  # one lane short
        _answer([0.0, 0.0, 0.0]),  # float actors
    ],
)
def test_a_native_lanes_bad_answer_is_refused_with_the_run_and_event(bad):
    model = RequestModel(small_scenario(subtasks=2))
    base, cost, context, z = _request(np.random.default_rng(2), model, 3)
    available = np.ones((3, model.n_actors), dtype=bool)
    available[2, 2] = False
    kernel = DecisionKernel(model, 3, Answers(bad), label="chooser", runs=[5, 6, 7])
    with pytest.raises(PolicyError, match=r"'chooser' returned .* at event 9 of run [567]"):
        kernel.decide(np.array([0, 1, 0]), base, cost, context, z, 9, 0.0, None, available)
    assert kernel.n_decisions == 0  # the request is not recorded


@pytest.mark.parametrize(
    "answer",
    [(np.array([0, 1, 3], dtype=np.int32), np.ones(3, dtype=np.float32)), ([0, 1, 3], [1.0] * 3)],
    ids=["int32 and float32", "lists"],
)
def test_valid_answers_in_other_types_are_taken(answer):
    model = RequestModel(small_scenario(subtasks=2))
    base, cost, context, z = _request(np.random.default_rng(2), model, 3)
    kernel = DecisionKernel(model, 3, Answers(answer), label="chooser")
    actors = kernel.decide(np.array([0, 1, 0]), base, cost, context, z, 0, 0.0)
    np.testing.assert_array_equal(actors, [0, 1, 3])
    np.testing.assert_array_equal(
        kernel.records(_tape(base, cost, context, z))["actor"][:, 0], actors
    )


def test_a_block_with_an_unknown_subtask_is_refused_before_any_decision():
    model = RequestModel(small_scenario(subtasks=2))
    rng = np.random.default_rng(4)
    R, E = 2, 6
    A, d = model.n_actors, len(model.actor_features)
    tape = EventArrays(
        np.zeros((R, E, 1)),
        np.zeros((R, E, len(model.shared_index))),
        np.zeros((R, E, A), dtype=np.int64),
        np.zeros((R, E, A, 4)),
        rng.uniform(0.5, 3.0, size=(R, E, A)),
        rng.uniform(1.0, 10.0, size=(R, E, A)),
        np.zeros((R, E, A), dtype=bool),
        np.zeros((R, E, A, d)),
    )
    for bad in (2, -1):
        types = np.zeros((R, E), dtype=np.int64)
        types[1, 4] = bad
        with pytest.raises(IndexError, match="one of the 2 subtask types"):
            replay(model, tape, types, [0.0] * E, None, None)


def test_task_mode_refuses_an_unknown_subtask():
    model = RequestModel(small_scenario(subtasks=2))
    online = OnlineDecisions(model, None, omniscient=True)
    base, cost, context, z = _request(np.random.default_rng(6), model, 1)
    arrays = _tape(base, cost, context, z)
    one = EventArrays(*(getattr(arrays, f)[0] for f in EventArrays.__slots__))
    with pytest.raises(IndexError, match="one of the 2 subtask types"):
        online.assign(0, 2, one, 0, 0.0)
    assert online.kernel.n_decisions == 0
    assert online.assign(0, 1, one, 0, 0.0) in range(model.n_actors)
