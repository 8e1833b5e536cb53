"""One run's exogenous world on one SimPy calendar: seeds, clock, humans, robots, processes.

Common random numbers (model-spec section 7): every source of randomness draws from
its own stream, spawned from the run's seed with a fixed key, so that every policy
of a run faces the same world and adding an actor or a policy leaves the other
streams untouched.
"""

from __future__ import annotations

import hashlib

import numpy as np
import simpy

from mission import processes
from mission.actors import (
    CREW_LOCATIONS,
    CrewMember,
    GroundController,
    History,
    Human,
    UrgentTimeout,
)
from mission.clock import SolClock
from mission.config import Scenario
from mission.schedule import ScheduledCrew, follows_schedule

#: how far past its last tick a world is run, so that the events at that tick are in
RUN_PAST = 1e-9

# stream keys: (source, index)
FAILURES, LOCATION, MEALS, STRESS, PHASE, TRANSITIONS, NOISE, POLICY = range(8)
# beyond the study (mission.engine.tasks, mission.drift); appended so the keys above never move
TASK_DURATION, TASK_FAILURE, HELP_TIME, DRIFT, TASK_NOISE = range(8, 13)
# a policy's stream, keyed by its label (policy_stream); POLICY (keyed by position in
# `policies:`) is retired: a policy's choices must not depend on the policies before it
POLICY_LABEL = 13
# a world process's stream (mission.processes), keyed by its label
WORLD_PROCESS = 14


def run_seed(study_seed: int, run: int) -> int:
    """The seed of run ``run`` of a study: enough to repeat that run alone."""
    seq = np.random.SeedSequence(study_seed, spawn_key=(run,))
    return int(seq.generate_state(1, dtype=np.uint64)[0] >> np.uint64(1))


def stream(seed: int, source: int, index: int = 0) -> np.random.Generator:
    """An independent generator for one source of randomness of one run."""
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(source, index)))


def label_key(label: str) -> tuple[int, ...]:
    """Four 32-bit words of the SHA-256 of ``label``'s UTF-8 bytes: a spawn key.

    Not Python's ``hash()``, which is salted per process: the key, and so every
    draw of the stream, must be the same in every process and on every machine.
    """
    digest = hashlib.sha256(label.encode("utf-8", "surrogatepass")).digest()
    return tuple(int.from_bytes(digest[i : i + 4], "little") for i in range(0, 16, 4))


def labelled_stream(seed: int, source: int, label: str) -> np.random.Generator:
    """The stream of source ``source`` (``POLICY_LABEL``, ``WORLD_PROCESS``) labelled
    ``label`` in the run with seed ``seed``.

    Keyed by the label (unique within a scenario), never by a position in the
    scenario's list, so that adding, removing or reordering others leaves its draws alone.
    """
    key = (source, *label_key(label))
    return np.random.default_rng(np.random.SeedSequence(seed, spawn_key=key))


def policy_stream(seed: int, label: str) -> np.random.Generator:
    """The random stream of the policy labelled ``label`` in the run with seed ``seed``."""
    return labelled_stream(seed, POLICY_LABEL, label)


def transition_matrix(table: dict[str, dict[str, float]]) -> np.ndarray:
    return np.array([[table[r][c] for c in CREW_LOCATIONS] for r in CREW_LOCATIONS])


def crew_transitions(scenario: Scenario, actor_index: int, seed: int) -> np.ndarray:
    """The crew member's transition matrix for this run.

    With ``crew.transition_prior`` each row is drawn from a Dirichlet centred on
    the scenario's row (zero entries stay zero), the robustness experiment.
    """
    spec = scenario.actors[actor_index]
    P = transition_matrix(spec.transitions or scenario.crew.transitions)
    prior = scenario.crew.transition_prior
    if prior is None:
        return P
    rng = stream(seed, TRANSITIONS, actor_index)
    drawn = np.zeros_like(P)
    for r in range(len(P)):
        support = P[r] > 0
        drawn[r, support] = rng.dirichlet(prior.concentration * P[r, support])
    return drawn


def study_mode_failures(scenario: Scenario, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Study mode: every robot fails every ``every_ticks``; types uniform.

    Returns ticks, robot indices and subtask indices, in calendar order (robots in
    scenario order within a tick). The first failure comes after one period.
    """
    f = scenario.failures
    n_robots = len(f.robots)
    end = scenario.clock.duration_ticks
    ticks = np.arange(f.every_ticks, end + 1, f.every_ticks, dtype=np.float64)
    ticks = np.repeat(ticks, n_robots)
    robots = np.tile(np.arange(n_robots), len(ticks) // max(n_robots, 1))
    types = stream(seed, FAILURES).integers(len(scenario.subtasks), size=len(ticks))
    return ticks, robots, types


class PeriodicRobot:
    """Study mode's robot: a SimPy process that fails at its ticks and raises each
    failure as a request on the world's calendar (``World.requests``). Its failures
    are the world's, not the policies': help is instantaneous in study mode."""

    def __init__(self, world: World, index: int, ticks: list[float], subtasks: list[int]):
        self.world = world
        self.index = index
        world.env.process(self._run(ticks, subtasks))

    def _run(self, ticks: list[float], subtasks: list[int]):
        env, raised = self.world.env, self.world.requests
        for tick, subtask in zip(ticks, subtasks, strict=True):
            # NORMAL priority: world events of the same tick (URGENT) come first
            yield env.timeout(tick - env.now)
            raised.append((env.now, self.index, subtask))


class World:
    """One run's world on one SimPy calendar: the sun/season clock, the humans, in
    study mode the robots raising their failures, and the scenario's own world
    processes (``world_processes:``, :mod:`mission.processes`). No policies: the
    engines decide the requests (study mode after the run, task mode as they come)."""

    def __init__(self, scenario: Scenario, seed: int, env: simpy.Environment | None = None):
        self.scenario = scenario
        self.seed = seed
        self.env = env or simpy.Environment()
        self.ticks_per_hour = scenario.clock.ticks_per_hour
        self.clock = SolClock(self.env, scenario.clock)
        self.humans: list[Human] = []
        #: study mode's requests as raised: ``(tick, robot, subtask)`` in calendar order
        self.requests: list[tuple[float, int, int]] = []
        g = scenario.ground
        for i, spec in enumerate(scenario.actors):
            meal, stress = stream(seed, MEALS, i), stream(seed, STRESS, i)
            if spec.kind == "crew" and follows_schedule(scenario, spec.name):
                human: Human = ScheduledCrew(self.env, spec.name, scenario, meal, stress)
            elif spec.kind == "crew":
                start = spec.initial_location or scenario.crew.initial_location
                human = CrewMember(
                    self.env,
                    spec.name,
                    scenario,
                    crew_transitions(scenario, i, seed),
                    CREW_LOCATIONS.index(start),
                    stream(seed, LOCATION, i),
                    meal,
                    stress,
                )
            else:
                phase = spec.phase_hours
                if phase is None:
                    phase = float(stream(seed, PHASE, i).uniform(0.0, g.cycle_hours))
                human = GroundController(self.env, spec.name, scenario, phase, meal, stress)
            self.humans.append(human)
        if scenario.failures.mode == "periodic":
            ticks, robots, types = study_mode_failures(scenario, seed)
            for r in range(len(scenario.failures.robots)):
                mine = robots == r
                PeriodicRobot(self, r, ticks[mine].tolist(), types[mine].tolist())
        for spec in scenario.world_processes:
            rng = labelled_stream(seed, WORLD_PROCESS, spec.display)
            self.env.process(processes.get(spec.name)(self, rng, **spec.params))

    # -- for world processes ------------------------------------------------------------
    @property
    def crew(self) -> list[Human]:
        return [h for h in self.humans if h.kind == "crew"]

    @property
    def ground(self) -> list[Human]:
        return [h for h in self.humans if h.kind == "ground"]

    def human(self, name: str) -> Human:
        for h in self.humans:
            if h.name == name:
                return h
        raise KeyError(f"no actor named {name!r}")

    @property
    def now_hours(self) -> float:
        return self.env.now / self.ticks_per_hour

    def timeout(self, ticks: float) -> simpy.Event:
        """An event ``ticks`` from now, processed before a failure at that instant."""
        return UrgentTimeout(self.env, ticks)

    def after_hours(self, hours: float) -> simpy.Event:
        """An event ``hours`` from now, processed before a failure at that instant."""
        return UrgentTimeout(self.env, hours * self.ticks_per_hour)

    # -- for the engines ----------------------------------------------------------------
    def run_until(self, tick: float) -> None:
        """Advance the calendar through ``tick`` (events at ``tick`` included)."""
        self.env.run(until=tick + RUN_PAST)

    def histories(self) -> list[History]:
        return [h.history() for h in self.humans]

    def raised(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Study mode's requests: ticks, robot indices and subtask indices."""
        if not self.requests:
            return np.empty(0), np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64)
        ticks, robots, types = zip(*self.requests, strict=True)
        return (
            np.array(ticks, dtype=np.float64),
            np.array(robots, dtype=np.int64),
            np.array(types, dtype=np.int64),
        )


def simulate_world(scenario: Scenario, seed: int) -> World:
    """One run's world, run on its calendar through the mission's last tick."""
    world = World(scenario, seed)
    world.run_until(scenario.clock.duration_ticks)
    return world
