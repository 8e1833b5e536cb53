"""Ask/tell: one run of a scenario driven one request at a time from outside.

``StudyRun(scenario, run)`` holds run ``run``'s world (the same world as run ``run`` of
a study: same seeds, same humans, same noise). ``ask()`` gives the next request as a
policy would see it (``policies.base.Request``: the subtask type, the shared context,
every actor's context with this run's proficiency, who is available); ``tell(actor)``
answers it and returns what happened (``Outcome``). The decision goes through the same
kernel as every policy of a study (``mission.engine.kernel.DecisionKernel``), so the
rewards, the oracle, the regret and the proficiency growth are the study's own.

Study mode only: there the humans' states do not depend on the choices, so the world
is simulated on its SimPy calendar once, up front (``simulate_block``), and the
requests are read from it in order; nothing is simulated twice. Task mode, where a
choice changes when the next request comes, would need its world paused at each
decision; it is refused with a message.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mission.config import Scenario
from mission.engine.kernel import DecisionKernel
from mission.engine.lockstep import simulate_block
from mission.engine.model import RequestModel
from policies.base import Request, Setting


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
                f"{scenario.name}: the ask/tell API runs study mode (failures.mode: "
                f"periodic) only; got failures.mode: {scenario.failures.mode}"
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
        available = self.available()
        if isinstance(actor, bool) or not isinstance(actor, int | np.integer):
            raise TypeError(f"actor {actor!r}: expected an actor index (an int)")
        if not 0 <= actor < len(available) or not available[actor]:
            free = ", ".join(str(a) for a in np.flatnonzero(available))
            raise ValueError(f"actor {actor} cannot be asked now (available: {free})")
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
        return Outcome(
            e,
            int(r["actor"][0]),
            reward,
            float(r["observed_reward"][0]),
            int(r["oracle_actor"][0]),
            oracle,
            oracle - reward,
        )
