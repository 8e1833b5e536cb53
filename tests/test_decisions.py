"""A policy's answer is checked where the engines consume it: a clear PolicyError, not a
wrong ledger (an unknown or busy actor, a probability outside (0, 1], not a Decision)."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest
import yaml
from conftest import small_scenario

from mission.engine.kernel import PolicyError as RunPolicyError
from mission.engine.lockstep import run_block
from mission.engine.tasks import run_tasks
from policies import registry
from policies.base import BaseSelector, Decision, PolicyError
from policies.lanes import lane_fault
from policies.linucb import DisjointLanes, LinUCBDisjoint

BAD_EVENT = 5


class Broken(BaseSelector):
    """The first available actor with probability 1, except at event ``BAD_EVENT``:
    then ``answer``. With ``fraction`` < 1 only runs whose policy stream starts below
    it are broken (the selector never sees the run; the test computes the stream)."""

    def __init__(self, answer: str = "int", fraction: float = 1.0):
        self.answer = answer
        self.fraction = fraction

    def bind(self, setting, rng):
        super().bind(setting, rng)
        self.armed = copy.deepcopy(rng).random() < self.fraction

    def select(self, request):
        if request.event != BAD_EVENT or not self.armed:
            return Decision(int(np.flatnonzero(request.available)[0]), 1.0)
        busy = np.flatnonzero(~np.asarray(request.available))
        return {
            "int": 1,
            "unknown": Decision(7, 1.0),
            "negative": Decision(-1, 1.0),
            "busy": Decision(int(busy[0]) if busy.size else 7, 1.0),
            "float_actor": Decision(1.0, 1.0),
            "zero": Decision(1, 0.0),
            "nan": Decision(1, math.nan),
            "inf": Decision(1, math.inf),
            "above_one": Decision(1, 1.5),
        }[self.answer]


class BrokenLanes(LinUCBDisjoint):
    """Native lanes that return a probability of 0 for lane 1 at event ``BAD_EVENT``."""

    def lanes(self, settings, rngs):
        return _ZeroAt(settings[0], len(settings), self.alpha, self.intercept)


class _ZeroAt(DisjointLanes):
    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        actors, probabilities = super().select_lanes(subtasks, z, contexts, event, hours, available)
        if event == BAD_EVENT and len(probabilities) > 1:
            probabilities = probabilities.copy()
            probabilities[1] = 0.0
        return actors, probabilities


@pytest.fixture(autouse=True)
def broken_registered(monkeypatch):
    registry.names()  # built-ins first
    monkeypatch.setitem(registry._BUILTIN, "_broken_for_test", Broken)
    monkeypatch.setitem(registry._BUILTIN, "_broken_lanes_for_test", BrokenLanes)


def scenario(answer: str, **over):
    policies = [{"name": "random"}, {"name": "_broken_for_test", "label": "mine", "answer": answer}]
    return small_scenario(**{"policies": policies, "clock": {"duration_days": 0.05}, **over})


EXPECTED = {
    "int": "returned 1 (int) at event 5 of run {run}, not a Decision: "
    "select must return Decision(actor, probability)",
    "unknown": "returned actor 7 at event 5 of run {run}, which is not an actor (expected 0..3)",
    "negative": "returned actor -1 at event 5 of run {run}, which is not an actor (expected 0..3)",
    "float_actor": "returned actor 1.0 (float) at event 5 of run {run}, expected an actor index",
    "zero": "returned probability 0.0 for actor 1 at event 5 of run {run}, expected a number "
    "with 0 < probability <= 1",
    "nan": "returned probability nan for actor 1 at event 5 of run {run}, expected",
    "inf": "returned probability inf for actor 1 at event 5 of run {run}, expected",
    "above_one": "returned probability 1.5 for actor 1 at event 5 of run {run}, expected",
}


@pytest.mark.parametrize("answer", sorted(EXPECTED))
def test_block_engine_names_policy_run_event_and_fault(answer: str):
    with pytest.raises(PolicyError) as info:
        run_block(scenario(answer), [2, 1])
    message = str(info.value)
    assert message.startswith("policy 'mine' ")
    assert EXPECTED[answer].format(run=2) in message


TASKS = {
    "failures": {"mode": "tasks", "robots": ["R1", "R2", "R3"]},
    "actors": {"crew": 1, "ground": 1},
    "subtasks": [
        {"name": s, "duration_minutes": 5.0, "failure_probability": 1.0}
        for s in ("navigate", "manipulate")
    ],
    "tasks": {"default": {"queue": ["navigate", "manipulate"]}, "duration_distribution": "fixed"},
    "assistance": {"duration": {"crew": {"mean_minutes": 30}, "ground": {"mean_minutes": 30}}},
    "clock": {"duration_days": 0.3},
}


def test_task_engine_refuses_a_busy_actor():
    """Three robots, two actors busy for half an hour per help: at event 5 one is busy."""
    with pytest.raises(PolicyError) as info:
        run_tasks(scenario("busy", **TASKS), 0)
    message = str(info.value)
    assert message.startswith("policy 'mine' returned actor ")
    assert " at event 5 of run 0, which is not available (available: " in message


def test_native_lanes_are_checked_too():
    policies = [{"name": "_broken_lanes_for_test", "label": "fast"}]
    s = small_scenario(policies=policies, clock={"duration_days": 0.05})
    with pytest.raises(PolicyError) as info:
        run_block(s, [4, 6, 8])
    assert str(info.value) == (
        "policy 'fast' returned probability 0.0 for actor 0 at event 5 of run 6, "
        "expected a number with 0 < probability <= 1 (the chance of this choice)"
    )


def test_the_error_is_one_class_wherever_imported():
    assert RunPolicyError is PolicyError


def test_lane_fault_finds_the_first_bad_lane():
    actors = np.array([0, 2, 1, 3])
    p = np.array([1.0, 0.5, 0.25, 1.0])
    assert lane_fault(actors, p, None, 4) is None
    available = np.ones((4, 4), dtype=bool)
    available[2, 1] = False
    assert lane_fault(actors, p, available, 4) == (
        2,
        "actor 1",
        "which is not available (available: 0, 2, 3)",
    )
    assert lane_fault(actors, np.array([1.0, np.nan, 0.0, 1.0]), None, 4)[0] == 1
    assert lane_fault(np.array([0, 4, 0, 0]), p, None, 4)[:2] == (1, "actor 4")
    assert "integer array" in lane_fault(actors.astype(float), p, None, 4)[2]


def test_a_study_with_a_broken_policy_reports_it_without_a_traceback(tmp_path, capsys):
    from mission.cli import main
    from mission.world import policy_stream, run_seed

    policy = {"name": "_broken_for_test", "label": "mine", "answer": "int", "fraction": 0.5}
    data = {
        "name": "broken",
        "clock": {"duration_days": 0.05},
        "actors": {"crew": 1, "ground": 1},
        "policies": [policy],
        "runs": 4,
        "seed": 1,
    }
    broken = [r for r in range(4) if policy_stream(run_seed(1, r), "mine").random() < 0.5]
    assert 0 < len(broken) < 4  # some runs fail, some do not
    path = tmp_path / "broken.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    code = main([str(path), "--out", str(tmp_path / "out"), "--jobs", "1", "--no-figures"])
    err = capsys.readouterr().err
    assert code == 1, err
    for r in broken:
        assert (
            f"run {r} failed: policies.base.PolicyError: policy 'mine' returned 1 (int) "
            f"at event 5 of run {r}, not a Decision: select must return "
            "Decision(actor, probability)"
        ) in err
    assert "Traceback" not in err
