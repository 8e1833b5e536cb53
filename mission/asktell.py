"""Ask/tell: one run of a scenario driven one request at a time from outside.

``StudyRun(scenario, run)`` holds run ``run``'s world (the same world as run ``run`` of
a study: same seeds, same humans, same noise). ``ask()`` gives the next request as a
policy would see it (``policies.base.Request``: the subtask type, the shared context,
every actor's context with this run's proficiency, who is available); ``tell(actor)``
answers it and returns what happened (``Outcome``). The decision goes through the same
kernel as every policy of a study (``mission.engine.kernel.DecisionKernel``), so the
rewards, the oracle, the regret and the proficiency growth are the study's own.

In study mode (``StudyRun``) the humans' states do not depend on the choices, so the
world is simulated on its SimPy calendar once, up front (``simulate_block``), and the
requests are read from it in order. In task mode (``TaskRun``) a choice changes when
the next request comes, so the world runs on its calendar until it raises a request
and waits there for the answer: the task-mode engine calls its policy from inside a
SimPy process, and ``TaskRun`` runs that world in a thread of its own that hands each
request over and blocks until it is told (one of the two threads runs at a time, so
the run is as deterministic as a study's). Either way nothing is simulated twice.
``open_run`` picks the one for the scenario.

With ``assistance.feedback: on_completion`` (task mode) a request's reward reaches the
policy when the help ends, several requests later: each ``Outcome`` lists in
``told`` the rewards that arrived since the previous answer, by request.
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field

import numpy as np

from mission.config import Scenario
from mission.engine.kernel import DecisionKernel, OnlineDecisions
from mission.engine.lockstep import simulate_block
from mission.engine.model import RequestModel
from mission.world import run_seed
from policies.base import BaseSelector, Decision, Request, Setting


@dataclass(frozen=True, slots=True)
class Outcome:
    """What answering one request gave: the chosen actor's expected reward, the reward a
    policy is told (with the scenario's observation noise), the oracle's choice and
    reward (among the available actors, with this run's proficiency) and the regret."""

    event: int
    actor: int
    reward: float
    observed_reward: float
    oracle_actor: int
    oracle_reward: float
    regret: float
    #: ``(event, observed reward)`` of every reward told to the policy since the
    #: previous answer: this request's own at once, or others' as their help ends
    told: tuple[tuple[int, float], ...] = field(default=())


class _Answer:
    """The lane the kernel asks: it chooses the actor the caller told."""

    actor = 0

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        return np.array([self.actor]), np.ones(1)

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        pass


class StudyRun:
    """Run ``run`` of a study-mode ``scenario``, asked and told one request at a time."""

    def __init__(self, scenario: Scenario, run: int, model: RequestModel | None = None):
        if scenario.failures.mode != "periodic":
            raise ValueError(
                f"{scenario.name}: StudyRun runs study mode (failures.mode: periodic); "
                "open_run picks TaskRun for task mode"
            )
        if scenario.sweep is not None:
            raise ValueError(f"{scenario.name}: a sweep has many scenarios; ask/tell takes one")
        self.scenario = scenario
        self.run = run
        self.model = model or RequestModel(scenario)
        self._world = simulate_block(scenario, self.model, [run])
        self._answer = _Answer()
        self._hours = self._world.hours
        n = len(self._hours)
        self._kernel = DecisionKernel(self.model, 1, self._answer, "ask_tell", [run], capacity=n)
        self.n_events = n
        self.event = 0

    @property
    def setting(self) -> Setting:
        """The problem's shape, as a policy is told it (no privileged knowledge)."""
        return self.model.setting({})

    @property
    def done(self) -> bool:
        return self.event >= self.n_events

    def close(self) -> None:
        """Nothing to release: the world was simulated up front."""

    def available(self) -> np.ndarray:
        """Who can be asked at the next request ``(n_actors,)``."""
        mask = self._world.available
        return np.ones(self.model.n_actors, bool) if mask is None else mask[0, self.event].copy()

    def ask(self) -> Request:
        """The next request, as a policy sees it (contexts with this run's proficiency)."""
        if self.done:
            raise IndexError(f"run {self.run} has no request left ({self.n_events} answered)")
        e, tape = self.event, self._world.tape
        subtask = int(self._world.types[0, e])
        contexts = tape.context[0, e].copy()
        column = self.model.proficiency_column
        if column is not None:
            contexts[:, column] = self._kernel.proficiency[0][:, subtask]
        return Request(
            subtask, tape.policy_z[0, e].copy(), contexts, self.available(), e, self._hours[e]
        )

    def tell(self, actor: int) -> Outcome:
        """Answer the next request with ``actor``; the world moves on to the one after."""
        if self.done:
            raise IndexError(f"run {self.run} has no request left ({self.n_events} answered)")
        check_answer(actor, self.available())
        e, tape, noise = self.event, self._world.tape, self._world.noise
        self._answer.actor = int(actor)
        self._kernel.decide(
            self._world.types[:, e],
            tape.base[:, e],
            tape.cost[:, e],
            tape.context[:, e],
            tape.policy_z[:, e],
            e,
            self._hours[e],
            None if noise is None else noise[:, e],
            None if self._world.available is None else self._world.available[:, e],
        )
        self.event += 1
        r = self._kernel.last_records()
        reward, oracle = float(r["reward"][0]), float(r["oracle_reward"][0])
        observed = float(r["observed_reward"][0])
        return Outcome(
            e,
            int(r["actor"][0]),
            reward,
            observed,
            int(r["oracle_actor"][0]),
            oracle,
            oracle - reward,
            ((e, observed),),
        )


def check_answer(actor: object, available: np.ndarray) -> None:
    """Refuse an answer that is not the index of an actor who can be asked now."""
    if isinstance(actor, bool) or not isinstance(actor, int | np.integer):
        raise TypeError(f"actor {actor!r}: expected an actor index (an int)")
    if not 0 <= actor < len(available) or not available[actor]:
        free = ", ".join(str(a) for a in np.flatnonzero(available))
        raise ValueError(f"actor {actor} cannot be asked now (available: {free})")


class _Abandoned(Exception):
    """Unwinds a task-mode world whose run was given up before its end."""


class _Relay(BaseSelector):
    """The policy a task-mode world asks: it hands each request to the caller's thread and
    waits for the answer; the rewards it is told are kept for the caller."""

    def __init__(self, asked: queue.Queue, answers: queue.Queue):
        self.asked, self.answers = asked, answers
        self.told: list[tuple[int, float]] = []

    def select(self, request: Request) -> Decision:
        self.asked.put(("request", request))
        actor = self.answers.get()
        if actor is None:
            raise _Abandoned
        return Decision(int(actor), 1.0)

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        self.told.append((int(request.event), float(reward)))


class TaskRun:
    """Run ``run`` of a task-mode ``scenario``, asked and told one request at a time
    (module docstring: the world waits in its own thread at each request)."""

    def __init__(self, scenario: Scenario, run: int, model: RequestModel | None = None):
        from mission.engine.tasks import simulate_policy

        if scenario.failures.mode != "tasks":
            raise ValueError(f"{scenario.name}: TaskRun runs task mode (failures.mode: tasks)")
        if scenario.sweep is not None:
            raise ValueError(f"{scenario.name}: a sweep has many scenarios; ask/tell takes one")
        self.scenario, self.run = scenario, run
        self.model = model or RequestModel(scenario)
        self._asked: queue.Queue = queue.Queue()
        self._answers: queue.Queue = queue.Queue()
        self._relay = _Relay(self._asked, self._answers)
        self._relay.bind(self.model.setting({}), np.random.default_rng(0))
        self._decisions = OnlineDecisions(self.model, self._relay, label="ask_tell", run=run)
        seed = run_seed(scenario.seed, run)

        def world() -> None:
            try:
                simulate_policy(scenario, self.model, seed, self._decisions)
            except _Abandoned:
                return
            except BaseException as exc:  # noqa: BLE001 - handed to the caller's thread
                self._asked.put(("failed", exc))
                return
            self._asked.put(("done", None))

        self._thread = threading.Thread(target=world, name=f"task-run-{run}", daemon=True)
        self._thread.start()
        self._pending: Request | None = None
        self.event = 0
        self.done = False
        self._next()

    @property
    def setting(self) -> Setting:
        """The problem's shape, as a policy is told it (no privileged knowledge)."""
        return self.model.setting({})

    def _next(self) -> None:
        kind, value = self._asked.get()
        if kind == "failed":
            self.done = True
            raise value
        self._pending = value if kind == "request" else None
        self.done = kind == "done"

    def available(self) -> np.ndarray:
        """Who can be asked at the next request ``(n_actors,)`` (the free actors)."""
        if self._pending is None:
            raise IndexError(f"run {self.run} has no request left ({self.event} answered)")
        return np.asarray(self._pending.available, dtype=bool).copy()

    def ask(self) -> Request:
        """The next request, as a policy sees it (only the free actors available)."""
        if self._pending is None:
            raise IndexError(f"run {self.run} has no request left ({self.event} answered)")
        return self._pending

    def tell(self, actor: int) -> Outcome:
        """Answer the next request with ``actor``; the world runs on to the next one."""
        check_answer(actor, self.available())
        e = self.event
        self._answers.put(int(actor))
        self._next()  # the decision is recorded before the world can raise another
        self.event += 1
        r = self._decisions.kernel.last_records()
        told, self._relay.told = tuple(self._relay.told), []
        reward, oracle = float(r["reward"][0]), float(r["oracle_reward"][0])
        return Outcome(
            e,
            int(r["actor"][0]),
            reward,
            float(r["observed_reward"][0]),
            int(r["oracle_actor"][0]),
            oracle,
            oracle - reward,
            told,
        )

    def close(self) -> None:
        """Give the run up: its world's thread unwinds (a finished run has none left)."""
        if self._thread.is_alive() and not self.done:
            self._answers.put(None)
            self._thread.join()
        self.done = True


def open_run(scenario: Scenario, run: int, model: RequestModel | None = None) -> StudyRun | TaskRun:
    """``StudyRun`` or ``TaskRun`` for the scenario's mode."""
    kind = TaskRun if scenario.failures.mode == "tasks" else StudyRun
    return kind(scenario, run, model)
