"""The fast study-mode engine: a block of runs stepped in lockstep.

In study mode (``failures.mode: periodic``) help is instantaneous and only
proficiency depends on the policy's choices, so the world of a run is the same for
every policy by construction (common random numbers). Each run's humans are
simulated once on their own SimPy calendar and their histories read at every
failure tick in one vectorised step (a *tape*, ``mission.run.build_tape``). Every
run of a study has the same failure ticks, so the tapes of a block of runs stack
into arrays with a leading run axis, and each policy replays them with one *lane*
per run (``policies.lanes``): request e of every run of the block, then request
e + 1. The bookkeeping below is element-wise across lanes, and lane-native policies
are too, so a run's ledger rows do not depend on which block it was in, nor on the
block size (tested against single runs and against the live engine).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mission.ledger import hand_prior
from mission.run import (
    EventArrays,
    Model,
    PolicyError,
    RunResult,
    _knowledge,
    _needs_informed,
    _noise,
    _trace,
    assemble,
    build_tape,
)
from mission.scenario import Scenario
from mission.world import periodic_failures, policy_stream, run_seed, simulate_world
from policies import registry
from policies.lanes import LaneSelector, lane_fault, lanes_of


@dataclass
class LaneRecords:
    """One run's decisions of one policy, in the columns ``assemble`` reads."""

    records: dict[str, np.ndarray]


def _stack(tapes: list[EventArrays]) -> EventArrays:
    return EventArrays(*(np.stack([getattr(t, f) for t in tapes]) for f in EventArrays.__slots__))


def replay(
    model: Model,
    tape: EventArrays,
    types: np.ndarray,
    hours: list[float],
    noise: np.ndarray | None,
    lanes: LaneSelector | None,
    label: str = "",
    runs: list[int] | None = None,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """Replay stacked tapes ``(R, E, ...)`` with one policy (``None``: the omniscient pass).

    Returns the records, each ``(R, E)`` (``context`` ``(R, E, d)``), and how often
    each actor was the oracle's best per subtask type ``(R, n_subtasks, n_actors)``.
    Every lane's answer is checked; a bad one raises ``PolicyError`` naming ``label``,
    the run (``runs[lane]``) and the event.
    """

    def broken(event: int, lane: int, what: str, why: str) -> PolicyError:
        return PolicyError(
            f"policy {label!r} returned {what} at event {event} of run {runs[lane]}, {why}"
        )

    R, E, A = tape.base.shape
    runs = list(range(R)) if runs is None else runs
    h = model.scenario.humans
    step, cap = h.proficiency_step, h.proficiency_cap
    proficiency = np.full((R, A, model.n_subtasks), h.proficiency_start)
    best_counts = np.zeros((R, model.n_subtasks, A), dtype=np.int64)
    rr = np.arange(R)
    # Rows are filled one event at a time, so they are kept event-major (E, R) and
    # turned around once at the end. What the choice does not feed back into
    # (cost, benefit, context of the chosen actor) is gathered after the loop.
    actor = np.empty((E, R), dtype=np.int64)
    probability = np.empty((E, R))
    chosen_proficiency = np.empty((E, R))
    reward_of = np.empty((E, R))
    observed_of = np.empty((E, R))
    oracle_actor = np.empty((E, R), dtype=np.int64)
    oracle_reward = np.empty((E, R))
    ones = np.ones(R)
    column = model.proficiency_column
    for e in range(E):
        j = types[:, e]
        prof = proficiency[rr, :, j]  # (R, A)
        base, cost = tape.base[:, e], tape.cost[:, e]
        rewards = base * prof / cost
        best = rewards.argmax(axis=1)
        if lanes is None:
            actors, probabilities = best, ones
        else:
            context = tape.context[:, e]
            if column is not None:
                context = context.copy()
                context[:, :, column] = prof
            z = tape.policy_z[:, e]
            try:
                actors, probabilities = lanes.select_lanes(j, z, context, e, hours[e])
            except PolicyError as exc:
                if exc.lane is None:
                    raise
                raise broken(e, exc.lane, exc.what, exc.why) from None
            fault = lane_fault(actors, probabilities, None, A)
            if fault is not None:
                raise broken(e, *fault)
        reward = rewards[rr, actors]
        observed = reward if noise is None else reward + noise[:, e][rr, actors]
        if lanes is not None:
            lanes.update_lanes(j, z, context, actors, observed)
        chosen_prof = prof[rr, actors]
        actor[e] = actors
        probability[e] = probabilities
        chosen_proficiency[e] = chosen_prof
        reward_of[e] = reward
        observed_of[e] = observed
        oracle_actor[e] = best
        oracle_reward[e] = rewards[rr, best]
        grown = chosen_prof + step
        proficiency[rr, actors, j] = grown if cap is None else np.minimum(grown, cap)
        best_counts[rr, j, best] += 1

    actor = actor.T
    chosen_proficiency = chosen_proficiency.T

    def chosen(values: np.ndarray) -> np.ndarray:  # (R, E, A, ...) -> (R, E, ...)
        index = actor.reshape(R, E, 1, *([1] * (values.ndim - 3)))
        return np.take_along_axis(values, index, axis=2)[:, :, 0]

    context = chosen(tape.context)
    if column is not None:
        context[:, :, column] = chosen_proficiency
    rec = {
        "actor": np.ascontiguousarray(actor),
        "probability": np.ascontiguousarray(probability.T),
        "benefit": chosen(tape.base) * chosen_proficiency,
        "cost": chosen(tape.cost),
        "reward": np.ascontiguousarray(reward_of.T),
        "observed_reward": np.ascontiguousarray(observed_of.T),
        "oracle_actor": np.ascontiguousarray(oracle_actor.T),
        "oracle_reward": np.ascontiguousarray(oracle_reward.T),
        "context": context,
    }
    return rec, best_counts


def run_block(scenario: Scenario, runs: list[int], model: Model | None = None) -> list[RunResult]:
    """Runs ``runs`` of a study-mode scenario in lockstep; one ``RunResult`` per run."""
    if scenario.failures.mode != "periodic":
        raise ValueError("the block engine runs study mode (failures.mode: periodic) only")
    model = model or Model(scenario)
    seeds = [run_seed(scenario.seed, r) for r in runs]
    tapes, types, noises = [], [], []
    ticks = robots = None
    for seed in seeds:
        ticks, robots, run_types = periodic_failures(scenario, seed)
        histories = simulate_world(scenario, seed, scenario.clock.duration_ticks)
        tape = build_tape(model, histories, ticks, run_types)
        if getattr(scenario, "drift", None) is not None:  # drifting humans (mission.drift)
            from mission.drift import drifted

            tape = drifted(model, tape, ticks, run_types, seed)
        tapes.append(tape)
        types.append(run_types)
        noises.append(_noise(scenario, seed, len(ticks), model.n_actors))
    stacked = _stack(tapes)
    all_types = np.stack(types)
    noise = None if noises[0] is None else np.stack(noises)
    hours = (ticks * scenario.clock.hours_per_tick).tolist()

    informed = [None] * len(runs)
    if _needs_informed(scenario):
        _, counts = replay(model, stacked, all_types, hours, noise, None)
        informed = list(counts)
    knowledge = [_knowledge(model, informed[r]) for r in range(len(runs))]
    per_policy = []
    for spec in scenario.policies:
        selector = registry.make(spec.name, spec.params)
        needs = getattr(selector, "requires", ())
        settings = [model.setting({k: kn[k] for k in needs}) for kn in knowledge]
        hand_prior(selector, settings[0])
        rngs = [policy_stream(seed, spec.display) for seed in seeds]
        lanes = lanes_of(selector, settings, rngs)
        rec = replay(model, stacked, all_types, hours, noise, lanes, spec.display, runs)[0]
        per_policy.append(rec)

    results = []
    events = np.arange(len(ticks))
    for i, (run, seed) in enumerate(zip(runs, seeds, strict=True)):
        outcomes = [
            LaneRecords({"event": events, **{k: v[i] for k, v in rec.items()}})
            for rec in per_policy
        ]
        columns = assemble(scenario, model, run, seed, ticks, robots, types[i], tapes[i], outcomes)
        trace = _trace(scenario, run, ticks, tapes[i]) if scenario.output.trace_run == run else None
        results.append(RunResult(run, seed, columns, trace))
    return results
