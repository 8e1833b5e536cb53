"""Task mode (``failures.mode: tasks``, model-spec section 4): robots with task queues
sharing busy assistants.

Each robot is a SimPy process working through its plan (goals -> tasks -> ordered
subtasks, ``tasks:``): a subtask lasts a random time, then fails with its type's
probability; a failure raises a request and the robot waits until help ends.

Requests go to one dispatcher per world. Each actor helps one robot at a time
(capacity 1): a request is resolved at once if some actor is free, else it joins
a FIFO queue and is resolved, in order, as soon as an actor frees up. Resolving
asks the policy with ``available`` = the free actors (off-duty controllers and
sleeping crew stay available, at the spec's cost penalty); the reward and the
oracle are the spec's, read when the request is resolved, the oracle over the
free actors. The chosen actor is held for the help duration (``assistance:``,
by subtask type and actor kind) plus, for a ground controller, the round-trip
light-time (``light_time:``): the controller is committed to the request from
dispatch until the robot hears back.

A task is complete when its last subtask has finished (help included), a goal when
its last task is; ``TaskLog`` records each, and ``run_tasks`` counts them per policy
and robot for ``tasks.csv`` (``completions``). Recording draws nothing.

Each policy gets its own world (who is busy, hence when robots resume, depends on
its choices). Common random numbers: every robot draws its subtask durations,
failure draws, help-time variates and reward noise from its own streams, one
draw per subtask or per help in order, so policies face the same task sequence
and the k-th help of a robot uses the same uniform variate whoever gives it.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass, field

import numpy as np
import simpy
from scipy.special import ndtri

from ledger.contract import (
    DELAY_HOURS,
    END_HOURS,
    HELP_HOURS,
    REQUEST_HOURS,
    START_HOURS,
    WAIT_HOURS,
)
from mission.actors import states_now
from mission.config import HelpTime, Plan, Scenario
from mission.drift import DriftPath
from mission.engine.kernel import OnlineDecisions
from mission.engine.model import RequestModel, knowledge, make_selector, needs_informed
from mission.engine.rows import PolicyRows, RunResult, assemble, trace
from mission.lighttime import round_trip_hours
from mission.world import (
    HELP_TIME,
    TASK_DURATION,
    TASK_FAILURE,
    TASK_NOISE,
    World,
    run_seed,
    stream,
)


def sample_duration(rng: np.random.Generator, mean: float, distribution: str, cv: float) -> float:
    """One subtask duration (same unit as ``mean``)."""
    if distribution == "fixed" or mean <= 0:
        return mean
    if distribution == "exponential":
        return float(rng.exponential(mean))
    sigma2 = math.log1p(cv * cv)
    return float(rng.lognormal(math.log(mean) - sigma2 / 2.0, math.sqrt(sigma2)))


def help_minutes(spec: HelpTime, u: float) -> float:
    """The ``u``-quantile of a help-time distribution (inverse CDF, for common numbers)."""
    m = spec.mean_minutes
    if spec.distribution == "fixed" or m <= 0:
        return m
    if spec.distribution == "exponential":
        return -m * math.log1p(-u)
    sd = spec.sd_minutes if spec.sd_minutes is not None else m / 2.0
    sigma2 = math.log1p((sd / m) ** 2)
    return math.exp(math.log(m) - sigma2 / 2.0 + math.sqrt(sigma2) * float(ndtri(u)))


def plan_for(scenario: Scenario, robot: str) -> Plan:
    t = scenario.tasks
    assert t is not None
    plan = t.plans.get(robot, t.default)
    assert plan is not None  # check_options guarantees a plan for every robot
    return plan


@dataclass
class Pending:
    """A request waiting for (or being given) help."""

    robot: int
    subtask: int
    request_tick: float
    done: simpy.Event
    variate: float
    noise: np.ndarray | None


#: what finishing a step of a plan completes besides the subtask (``plan_ends``)
ENDS_NOTHING, ENDS_TASK, ENDS_GOAL = 0, 1, 2


@dataclass(frozen=True, slots=True)
class Completion:
    """A task completed (its last subtask finished, help included); ``goal_done``: the
    task was its goal's last, so the goal is complete too."""

    tick: float
    robot: int
    goal: str
    task: str
    goal_done: bool


@dataclass
class TaskLog:
    """What happened in one policy's world (for the ledger and for tests)."""

    #: per robot, ``(start tick, goal, task, subtask index)`` of every subtask begun
    work: list[list[tuple[float, str, str, int]]]
    #: per decision: robot, subtask, actor and the help's ticks
    helps: list[dict] = field(default_factory=list)
    #: per robot, how many subtasks finished (help included) before the mission ended
    subtasks_done: list[int] = field(default_factory=list)
    #: every task completed, in time order; with ``repeat`` each pass counts again
    completions: list[Completion] = field(default_factory=list)

    def counts(self, robot: int) -> tuple[int, int, int]:
        """(subtasks, tasks, goals) ``robot`` completed."""
        mine = [c for c in self.completions if c.robot == robot]
        return self.subtasks_done[robot], len(mine), sum(c.goal_done for c in mine)


def plan_ends(plan: Plan) -> list[int]:
    """Per step of ``plan.steps()``: ENDS_NOTHING, or ENDS_TASK / ENDS_GOAL when
    finishing it completes its task / its task and goal (by position: names may repeat)."""
    goals = (
        [[len(plan.queue)]]
        if plan.queue is not None
        else [[len(t.subtasks) for t in g.tasks] for g in plan.goals or []]
    )
    ends: list[int] = []
    for tasks in goals:
        for k, n in enumerate(tasks):
            ends += [ENDS_NOTHING] * (n - 1) + [ENDS_GOAL if k == len(tasks) - 1 else ENDS_TASK]
    return ends


class Dispatcher:
    """Hands requests to free actors, in arrival order, through the policy."""

    def __init__(
        self,
        scenario: Scenario,
        model: RequestModel,
        world: World,
        decisions: OnlineDecisions,
        log: TaskLog,
        drift_path,
    ):
        self.s = scenario
        self.model = model
        self.world = world
        self.env = world.env
        self.decisions = decisions
        self.log = log
        self.drift_path = drift_path
        self.busy = np.zeros(model.n_actors, dtype=bool)
        self.queue: deque[Pending] = deque()
        self.events = 0
        self.tpm = 1.0 / scenario.clock.tick_minutes  # ticks per minute
        self.kinds = [a.kind for a in scenario.actors]
        # an actor a world process makes available again may serve the queue at once
        for human in world.humans:
            human.on_condition_change.append(self._serve)

    def request(self, pending: Pending) -> None:
        self.queue.append(pending)
        self._serve()

    def _free(self) -> np.ndarray:
        """The actors who can take a request now: not busy, and not made unavailable
        by a world process."""
        return ~self.busy & np.array([h.available for h in self.world.humans])

    def _serve(self) -> None:
        while self.queue:
            free = self._free()  # once per request: it reads every human
            if not free.any():
                return
            self._resolve(self.queue.popleft(), free)

    def _help_ticks(self, p: Pending) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Help duration, light delay and mean help duration of each actor (ticks)."""
        a = self.s.assistance
        name = self.s.subtask_names[p.subtask]
        A = self.model.n_actors
        duration, mean = np.zeros(A), np.zeros(A)
        if a is not None:
            for v, kind in enumerate(self.kinds):
                spec = a.help_time(name, kind)
                duration[v] = help_minutes(spec, p.variate) * self.tpm
                mean[v] = spec.mean_minutes * self.tpm
        hours = self.env.now * self.s.clock.hours_per_tick
        trip = round_trip_hours(self.s.light_time, hours) * self.s.clock.ticks_per_hour
        delay = np.array([trip if k == "ground" else 0.0 for k in self.kinds])
        return duration, delay, mean

    def _resolve(self, p: Pending, free: np.ndarray) -> None:
        now = self.env.now
        codes, state = states_now(self.world.humans, now)
        weights = None if self.drift_path is None else self.drift_path.weights([now], [p.subtask])
        arrays = self.model.event_arrays(
            np.array([now]), codes[None], state[None], np.array([p.subtask]), weights=weights
        )
        duration, delay, mean = self._help_ticks(p)
        extra = np.array([h.extra_cost for h in self.world.humans])
        if extra.any():
            arrays = dataclasses.replace(arrays, cost=arrays.cost + extra[None, :])
        a = self.s.assistance
        if a is not None and a.idle_cost_per_hour > 0:
            idle_hours = (now - p.request_tick + mean + delay) * self.s.clock.hours_per_tick
            arrays = dataclasses.replace(
                arrays, cost=arrays.cost + a.idle_cost_per_hour * idle_hours[None, :]
            )
        e = self.events
        self.events += 1
        hours = now * self.s.clock.hours_per_tick
        # on_completion: the policy hears the reward when the robot hears back, so the
        # requests decided meanwhile are decided without it
        later = a is not None and a.feedback == "on_completion"
        actor = self.decisions.assign(
            e, p.subtask, arrays, 0, hours, available=free, noise=p.noise, learn=not later
        )
        held = self.decisions.held if later else None
        self.busy[actor] = True
        end = now + duration[actor] + delay[actor]
        self.log.helps.append(
            {
                "event": e,
                "robot": p.robot,
                "subtask": p.subtask,
                "actor": actor,
                "request": p.request_tick,
                "start": now,
                "end": end,
                "help": duration[actor],
                "delay": delay[actor],
            }
        )
        self.env.process(self._release(actor, end, p.done, held))

    def _release(self, actor: int, end: float, done: simpy.Event, held: tuple | None = None):
        yield self.env.timeout(end - self.env.now)
        if held is not None:  # before the actor frees up: the next decision knows it
            self.decisions.tell(held)
        self.busy[actor] = False
        done.succeed()
        self._serve()


class TaskRobot:
    """A robot working through its plan; a failed subtask waits for help."""

    def __init__(
        self,
        env: simpy.Environment,
        index: int,
        scenario: Scenario,
        seed: int,
        dispatcher: Dispatcher,
        log: TaskLog,
    ):
        self.env = env
        self.index = index
        self.scenario = scenario
        self.dispatcher = dispatcher
        self.log = log
        self.plan = plan_for(scenario, scenario.failures.robots[index])
        self.duration_rng = stream(seed, TASK_DURATION, index)
        self.failure_rng = stream(seed, TASK_FAILURE, index)
        self.help_rng = stream(seed, HELP_TIME, index)
        self.noise_rng = stream(seed, TASK_NOISE, index)
        env.process(self._run())

    def _run(self):
        s = self.scenario
        t = s.tasks
        ends = plan_ends(self.plan)
        steps = [
            (g, k, s.subtask_names.index(sub), end)
            for (g, k, sub), end in zip(self.plan.steps(), ends, strict=True)
        ]
        tpm = 1.0 / s.clock.tick_minutes
        sd = s.rewards.noise_sd
        n_actors = len(s.actors)
        work = self.log.work[self.index]
        while True:
            for goal, task, j, end in steps:
                spec = s.subtasks[j]
                work.append((self.env.now, goal, task, j))
                minutes = sample_duration(
                    self.duration_rng, spec.duration_minutes, t.duration_distribution, t.duration_cv
                )
                yield self.env.timeout(minutes * tpm)
                if self.failure_rng.random() < spec.failure_probability:
                    done = self.env.event()
                    noise = self.noise_rng.normal(0.0, sd, size=n_actors) if sd > 0 else None
                    self.dispatcher.request(
                        Pending(
                            self.index, j, self.env.now, done, float(self.help_rng.random()), noise
                        )
                    )
                    yield done
                self._finished(goal, task, end)
            if not self.plan.repeat:
                return

    def _finished(self, goal: str, task: str, end: int) -> None:
        # run_until stops the world at the horizon: what is recorded here finished by then
        self.log.subtasks_done[self.index] += 1
        if end != ENDS_NOTHING:
            self.log.completions.append(
                Completion(self.env.now, self.index, goal, task, end == ENDS_GOAL)
            )


def simulate_policy(
    scenario: Scenario, model: RequestModel, seed: int, decisions: OnlineDecisions
) -> TaskLog:
    """One policy's world through the mission: robots, dispatcher, humans."""
    world = World(scenario, seed)
    robots = scenario.failures.robots
    log = TaskLog(work=[[] for _ in robots], subtasks_done=[0] * len(robots))
    drift_path = None
    if scenario.drift is not None:
        drift_path = DriftPath(scenario, model.population, seed)
    dispatcher = Dispatcher(scenario, model, world, decisions, log, drift_path)
    for r in range(len(scenario.failures.robots)):
        TaskRobot(world.env, r, scenario, seed, dispatcher, log)
    world.run_until(scenario.clock.duration_ticks)
    return log


def run_tasks(scenario: Scenario, run: int, model: RequestModel | None = None) -> RunResult:
    """One Monte Carlo run in task mode, every policy in its own world."""
    model = model or RequestModel(scenario)
    seed = run_seed(scenario.seed, run)
    informed = None
    if needs_informed(scenario):
        oracle = OnlineDecisions(model, None, omniscient=True)
        simulate_policy(scenario, model, seed, oracle)
        informed = oracle.best_counts
    told = knowledge(model, informed)
    rows: list[PolicyRows] = []
    done: list[tuple[str, str, int, int, int]] = []
    for p in range(len(scenario.policies)):
        selector = make_selector(scenario, model, p, seed, told)
        label = scenario.policies[p].display
        decisions = OnlineDecisions(model, selector, label=label, run=run)
        log = simulate_policy(scenario, model, seed, decisions)
        rows.append(policy_rows(scenario, decisions, log))
        done += [(label, robot, *log.counts(r)) for r, robot in enumerate(scenario.failures.robots)]
    columns = assemble(scenario, model, run, seed, rows)
    run_trace = None
    if scenario.output.trace_run == run and rows:
        run_trace = trace(scenario, run, rows[0])
    return RunResult(run, seed, columns, run_trace, tuple(done))


def policy_rows(scenario: Scenario, decisions: OnlineDecisions, log: TaskLog) -> PolicyRows:
    """One policy's rows: the kernel's records, then the contract's ``TASK_COLUMNS``.

    Ticks are the starts of help.
    """
    hpt = scenario.clock.hours_per_tick

    def col(key: str, dtype: type = float) -> np.ndarray:
        return np.array([x[key] for x in log.helps], dtype=dtype)

    start, request, end = col("start"), col("request"), col("end")
    extra = {
        REQUEST_HOURS: request * hpt,
        START_HOURS: start * hpt,
        END_HOURS: end * hpt,
        WAIT_HOURS: (start - request) * hpt,
        HELP_HOURS: col("help") * hpt,
        DELAY_HOURS: col("delay") * hpt,
    }
    tape = decisions.tape()
    return PolicyRows(
        start,
        col("robot", np.int64),
        col("subtask", np.int64),
        tape.codes,
        tape.asleep,
        tape.policy_z,
        decisions.columns(),
        extra,
        tape.state,
    )
