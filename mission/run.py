"""One Monte Carlo run: the world, the failure stream, every policy, ledger rows.

Two engines share every piece of arithmetic:

* ``run_study_mode`` (the fast path, ``mission.block``). In study mode help is
  instantaneous and only proficiency depends on the policy's choices, so the world
  is the same for every policy by construction (common random numbers). The humans
  are simulated once on the SimPy calendar; their recorded histories are read at
  every failure tick in one vectorised step (a *tape*); then each policy replays
  the tape, keeping only its own proficiency table and learner state, for a whole
  block of runs at once.
* ``run_live`` (the general path). Robots are SimPy processes that raise failures
  on the calendar; each request is resolved when it happens from the humans' lazy
  state. Each policy gets its own world. Task mode (choices that feed back into the
  world) needs this path; in study mode both give byte-identical ledgers (tested).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import simpy

from mission.actors import ASLEEP_CODES, EVA, LOCATIONS, History
from mission.clock import environment
from mission.ledger import hand_prior
from mission.rewards import Population, assistance_cost, base_benefit, draw_population
from mission.scenario import REWARD_ACTOR_FEATURES, Scenario
from mission.world import NOISE, World, periodic_failures, policy_stream, run_seed, stream
from policies import registry
from policies.base import PolicyError, Request, Setting, decision_fault

_LOC_FEATURES = {
    "loc_sleeping": 0,
    "loc_habitat": 1,
    "loc_eva": 2,
    "loc_on_duty": 3,
    "loc_off_duty": 4,
}


@dataclass(frozen=True, slots=True)
class EventArrays:
    """Everything exogenous about a batch of ``n`` requests (leading axis ``n``).

    ``base`` is the benefit before proficiency, ``[z, x_v] . w_vj``; ``cost`` includes
    the asleep/EVA penalties; ``context`` is the policy's actor context with the
    proficiency column (if any) left at zero, to be filled per policy.
    """

    z: np.ndarray  # (n, 2) reward-model shared context
    policy_z: np.ndarray  # (n, k) the policy's shared context
    codes: np.ndarray  # (n, A) location codes
    state: np.ndarray  # (n, A, 4) reward-model actor features
    base: np.ndarray  # (n, A)
    cost: np.ndarray  # (n, A)
    asleep: np.ndarray  # (n, A) bool
    context: np.ndarray  # (n, A, d)


class Model:
    """The scenario's fixed parts for one study: population, feature layout, setting."""

    def __init__(self, scenario: Scenario, population: Population | None = None):
        self.scenario = scenario
        self.population = population or draw_population(scenario)
        self.is_crew = np.array([a.kind == "crew" for a in scenario.actors])
        self.shared_index = [("season", "light").index(f) for f in scenario.context.shared]
        self.actor_features = tuple(scenario.context.actor)
        self.proficiency_column = (
            self.actor_features.index("proficiency")
            if "proficiency" in self.actor_features
            else None
        )
        self.n_actors = len(scenario.actors)
        self.n_subtasks = len(scenario.subtasks)

    def setting(self, knowledge: dict) -> Setting:
        s = self.scenario
        return Setting(
            actor_names=s.actor_names,
            actor_kinds=tuple(a.kind for a in s.actors),
            subtask_names=s.subtask_names,
            shared_features=tuple(s.context.shared),
            actor_features=self.actor_features,
            knowledge=knowledge,
        )

    def event_arrays(
        self,
        ticks: np.ndarray,
        codes: np.ndarray,
        state: np.ndarray,
        types: np.ndarray,
        weights: np.ndarray | None = None,
    ) -> EventArrays:
        """Reward-model and context arrays for requests at ``ticks`` of ``types``.

        ``weights`` ``(n, A, 6)`` replaces the population's fixed weights per event
        (drifting humans, ``mission.drift``); None is the study's model.
        """
        s = self.scenario
        n, A = codes.shape
        z = environment(s.clock, ticks)
        features = np.concatenate([np.broadcast_to(z[:, None, :], (n, A, 2)), state], axis=-1)
        if weights is None:
            weights = self.population.weights[:, types, :].transpose(1, 0, 2)
        base = base_benefit(features, weights)
        asleep = np.isin(codes, ASLEEP_CODES)
        cost = assistance_cost(
            self.population.costs[types][:, None],
            asleep,
            codes == EVA,
            s.rewards.asleep_penalty,
            s.rewards.eva_penalty,
        )
        context = np.zeros((n, A, len(self.actor_features)))
        for c, name in enumerate(self.actor_features):
            if name in REWARD_ACTOR_FEATURES:
                context[:, :, c] = state[:, :, REWARD_ACTOR_FEATURES.index(name)]
            elif name in _LOC_FEATURES:
                context[:, :, c] = codes == _LOC_FEATURES[name]
            elif name == "asleep":
                context[:, :, c] = asleep
            elif name == "is_crew":
                context[:, :, c] = self.is_crew[None, :]
        return EventArrays(z, z[:, self.shared_index], codes, state, base, cost, asleep, context)


@dataclass
class Assignment:
    """One policy's decisions in one run: its selector, proficiency table and records.

    ``omniscient=True`` makes it take the oracle's best actor instead of asking a
    selector (the first pass of ``informed_static``).
    """

    model: Model
    selector: object | None
    noise: np.ndarray | None = None
    omniscient: bool = False
    records: dict[str, list] = field(default_factory=dict)
    #: the policy's label and the run, for the message of a PolicyError
    label: str = ""
    run: int = 0

    def __post_init__(self):
        h = self.model.scenario.humans
        self.proficiency = np.full(
            (self.model.n_actors, self.model.n_subtasks), h.proficiency_start
        )
        self.step = h.proficiency_step
        self.cap = h.proficiency_cap
        self.best_counts = np.zeros((self.model.n_subtasks, self.model.n_actors), dtype=np.int64)
        self.records = {k: [] for k in _RECORD_FIELDS}
        self._all = np.ones(self.model.n_actors, dtype=bool)

    def assign(
        self,
        event: int,
        subtask: int,
        arrays: EventArrays,
        row: int,
        hours: float,
        available: np.ndarray | None = None,
    ) -> int:
        """Resolve one request (row ``row`` of ``arrays``); returns the chosen actor."""
        available = self._all if available is None else available
        prof = self.proficiency[:, subtask]
        base, cost = arrays.base[row], arrays.cost[row]
        rewards = base * prof / cost
        if available is self._all:
            best = int(rewards.argmax())
        else:
            best = int(np.where(available, rewards, -np.inf).argmax())
        self.best_counts[subtask, best] += 1
        context = arrays.context[row]
        if self.model.proficiency_column is not None:
            context = context.copy()
            context[:, self.model.proficiency_column] = prof
        if self.omniscient:
            actor, probability, request, decision = best, 1.0, None, None
        else:
            request = Request(subtask, arrays.policy_z[row], context, available, event, hours)
            decision = self.selector.select(request)
            fault = decision_fault(decision, available)
            if fault is not None:
                raise PolicyError(
                    f"policy {self.label!r} returned {fault[0]} at event {event} "
                    f"of run {self.run}, {fault[1]}"
                )
            actor, probability = int(decision.actor), float(decision.probability)
        reward = float(rewards[actor])
        observed = reward + float(self.noise[actor]) if self.noise is not None else reward
        if request is not None:
            self.selector.update(request, decision, observed)
        r = self.records
        r["event"].append(event)
        r["actor"].append(actor)
        r["probability"].append(probability)
        r["benefit"].append(float(base[actor] * prof[actor]))
        r["cost"].append(float(cost[actor]))
        r["reward"].append(reward)
        r["observed_reward"].append(observed)
        r["oracle_actor"].append(best)
        r["oracle_reward"].append(float(rewards[best]))
        r["context"].append(context[actor])
        grown = prof[actor] + self.step
        self.proficiency[actor, subtask] = grown if self.cap is None else min(grown, self.cap)
        return actor


_RECORD_FIELDS = (
    "event",
    "actor",
    "probability",
    "benefit",
    "cost",
    "reward",
    "observed_reward",
    "oracle_actor",
    "oracle_reward",
    "context",
)


@dataclass(frozen=True)
class RunResult:
    """One run's ledger rows in columnar form (see ``mission.ledger``)."""

    run: int
    seed: int
    columns: dict[str, np.ndarray]
    trace: dict[str, np.ndarray] | None = None

    @property
    def n_rows(self) -> int:
        return len(self.columns["event"])


def build_tape(model: Model, histories: list[History], ticks: np.ndarray, types: np.ndarray):
    codes = np.empty((len(ticks), model.n_actors), dtype=np.int64)
    state = np.empty((len(ticks), model.n_actors, 4))
    for a, hist in enumerate(histories):
        codes[:, a], state[:, a, :] = hist.states_at(ticks)
    return model.event_arrays(ticks, codes, state, types)


def make_selector(scenario: Scenario, model: Model, p: int, seed: int, knowledge: dict):
    spec = scenario.policies[p]
    selector = registry.make(spec.name, spec.params)
    setting = model.setting({k: knowledge[k] for k in getattr(selector, "requires", ())})
    hand_prior(selector, setting)
    selector.bind(setting, policy_stream(seed, spec.display))
    return selector


def _knowledge(model: Model, informed: np.ndarray | None) -> dict:
    return {
        "success_failure_ratio": model.population.success_failure_ratio,
        "informed_table": informed,
    }


def _needs_informed(scenario: Scenario) -> bool:
    return any(
        "informed_table" in getattr(registry.get(p.name), "requires", ()) for p in scenario.policies
    )


def run_study_mode(scenario: Scenario, run: int, model: Model | None = None) -> RunResult:
    """The fast engine for one run: a block of one (``mission.block``)."""
    from mission.block import run_block

    return run_block(scenario, [run], model)[0]


def _noise(scenario: Scenario, seed: int, n_events: int, n_actors: int) -> np.ndarray | None:
    sd = scenario.rewards.noise_sd
    if sd <= 0:
        return None
    return stream(seed, NOISE).normal(0.0, sd, size=(n_events, n_actors))


def assemble(
    scenario: Scenario,
    model: Model,
    run: int,
    seed: int,
    ticks: np.ndarray,
    robots: np.ndarray,
    types: np.ndarray,
    tape: EventArrays,
    outcomes: list[Assignment],
) -> dict[str, np.ndarray]:
    """Columnar ledger rows of one run, policies in scenario order."""
    parts: dict[str, list[np.ndarray]] = {}
    labels = scenario.policy_labels
    for p, outcome in enumerate(outcomes):
        r = outcome.records
        events = np.asarray(r["event"], dtype=np.int64)
        actor = np.asarray(r["actor"], dtype=np.int64)
        reward = np.asarray(r["reward"])
        oracle_reward = np.asarray(r["oracle_reward"])
        regret = oracle_reward - reward
        n = len(events)
        cols = {
            "run": np.full(n, run, dtype=np.int64),
            "seed": np.full(n, seed, dtype=np.int64),
            "policy": np.full(n, p, dtype=np.int64),
            "event": events,
            "tick": ticks[events],
            "hours": ticks[events] * scenario.clock.hours_per_tick,
            "robot": robots[events],
            "subtask": types[events],
            "actor": actor,
            "location": tape.codes[events, actor],
            "asleep": tape.asleep[events, actor],
            "probability": np.asarray(r["probability"], dtype=float),
            "benefit": np.asarray(r["benefit"]),
            "cost": np.asarray(r["cost"]),
            "reward": reward,
            "observed_reward": np.asarray(r["observed_reward"]),
            "oracle_actor": np.asarray(r["oracle_actor"], dtype=np.int64),
            "oracle_reward": oracle_reward,
            "regret": regret,
            "cum_regret": np.cumsum(regret),
        }
        z = tape.policy_z[events]
        for k, name in enumerate(scenario.context.shared):
            cols[f"z_{name}"] = z[:, k]
        ctx = np.asarray(r["context"]).reshape(n, len(model.actor_features))
        for k, name in enumerate(model.actor_features):
            cols[f"x_{name}"] = ctx[:, k]
        for key, value in cols.items():
            parts.setdefault(key, []).append(value)
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["_labels"] = {
        "policy": labels,
        "robot": tuple(scenario.failures.robots),
        "subtask": scenario.subtask_names,
        "actor": scenario.actor_names,
        "oracle_actor": scenario.actor_names,
        "location": LOCATIONS,
    }
    return out


def _trace(scenario: Scenario, run: int, ticks: np.ndarray, tape: EventArrays) -> dict:
    """Every actor's state at every failure tick of this run (for the actor-trace figure)."""
    n, A = tape.codes.shape
    return {
        "run": np.full(n * A, run),
        "tick": np.repeat(ticks, A),
        "hours": np.repeat(ticks * scenario.clock.hours_per_tick, A),
        "actor": np.tile(np.arange(A), n),
        "location": tape.codes.reshape(-1),
        "time_awake": tape.state[:, :, 0].reshape(-1),
        "time_in_location": tape.state[:, :, 1].reshape(-1),
        "time_since_food": tape.state[:, :, 2].reshape(-1),
        "stress": tape.state[:, :, 3].reshape(-1),
    }


# ----------------------------------------------------------------------------------------
# the live engine


class PeriodicRobot:
    """A robot that fails every ``every_ticks`` and asks the dispatcher for help."""

    def __init__(self, env: simpy.Environment, index: int, failures, dispatch):
        self.env = env
        self.index = index
        self.failures = failures  # iterator of (tick, subtask) for this robot
        self.dispatch = dispatch
        env.process(self._run())

    def _run(self):
        for tick, subtask in self.failures:
            yield self.env.timeout(tick - self.env.now)
            self.dispatch(self.index, subtask)


def run_live(scenario: Scenario, run: int, model: Model | None = None) -> RunResult:
    """The general engine: each policy in its own SimPy world, requests resolved live."""
    model = model or Model(scenario)
    seed = run_seed(scenario.seed, run)
    ticks_all, robots_all, types_all = periodic_failures(scenario, seed)
    noise = _noise(scenario, seed, len(ticks_all), model.n_actors)
    hpt = scenario.clock.hours_per_tick
    drift_path = None
    if scenario.drift is not None:  # drifting humans, as in run_study_mode
        from mission.drift import DriftPath

        drift_path = DriftPath(scenario, model.population, seed)

    def live(assignment: Assignment) -> Assignment:
        world = World(scenario, seed)
        counter = iter(range(len(ticks_all)))

        def dispatch(robot: int, subtask: int) -> None:
            e = next(counter)
            now = world.env.now
            states = [h.state_at(now) for h in world.humans]
            codes = np.array([[s.location for s in states]], dtype=np.int64)
            state = np.array(
                [[[s.time_awake, s.time_in_location, s.time_since_food, s.stress] for s in states]]
            )
            weights = None if drift_path is None else drift_path.weights([now], [subtask])
            arrays = model.event_arrays(
                np.array([now]), codes, state, np.array([subtask]), weights=weights
            )
            if noise is not None:
                assignment.noise = noise[e]
            assignment.assign(e, subtask, arrays, 0, now * hpt)
            tapes.append(arrays)

        tapes: list[EventArrays] = []
        for r in range(len(scenario.failures.robots)):
            mine = robots_all == r
            PeriodicRobot(
                world.env,
                r,
                zip(ticks_all[mine].tolist(), types_all[mine].tolist(), strict=True),
                dispatch,
            )
        world.run_until(scenario.clock.duration_ticks)
        assignment.tape = tapes
        return assignment

    informed = None
    if _needs_informed(scenario):
        informed = live(Assignment(model, None, omniscient=True)).best_counts
    knowledge = _knowledge(model, informed)
    outcomes = []
    tape = None
    for p in range(len(scenario.policies)):
        selector = make_selector(scenario, model, p, seed, knowledge)
        label = scenario.policies[p].display
        outcome = live(Assignment(model, selector, label=label, run=run))
        outcomes.append(outcome)
        tape = _concat_tape(outcome.tape)
    columns = assemble(scenario, model, run, seed, ticks_all, robots_all, types_all, tape, outcomes)
    trace = _trace(scenario, run, ticks_all, tape) if scenario.output.trace_run == run else None
    return RunResult(run, seed, columns, trace)


def run_engine(scenario: Scenario, run: int, model: Model | None = None) -> RunResult:
    """One run with the right engine: fast in study mode, live otherwise."""
    if scenario.failures.mode == "periodic":
        return run_study_mode(scenario, run, model)
    if scenario.failures.mode == "tasks":  # robots with task queues: mission.tasks
        from mission.tasks import run_tasks

        return run_tasks(scenario, run, model)
    return run_live(scenario, run, model)


def _concat_tape(parts: list[EventArrays]) -> EventArrays:
    return EventArrays(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in EventArrays.__slots__)
    )
