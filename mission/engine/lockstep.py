"""Study mode (``failures.mode: periodic``): a block of runs stepped in lockstep.

Help is instantaneous and only proficiency depends on the policy's choices, so the
world of a run is the same for every policy by construction (common random
numbers). Each run's world (clock, humans, robots raising their failures, the
scenario's own world processes) runs once on its SimPy calendar
(``mission.world.simulate_world``); the humans' recorded histories are then read at
every request the robots raised, in one vectorised step (a *tape*, ``build_tape``).
Every run of a study has the same failure ticks, so the tapes of a block of runs stack into arrays with a leading run axis, and each policy replays
them through the decision kernel with one lane per run (``policies.lanes``):
request e of every run of the block, then request e + 1.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np

from ledger.prior import hand_prior
from mission.actors import read_conditions
from mission.config import Scenario
from mission.drift import drifted
from mission.engine.kernel import DecisionKernel
from mission.engine.model import (
    EventArrays,
    RequestModel,
    block_tape,
    knowledge,
    needs_informed,
    observation_noise,
)
from mission.engine.rows import PolicyRows, RunResult, assemble, trace
from mission.world import policy_stream, run_seed, simulate_world
from policies import registry
from policies.lanes import LaneSelector, lanes_of


def replay(
    model: RequestModel,
    tape: EventArrays,
    types: np.ndarray,
    hours: list[float],
    noise: np.ndarray | None,
    lanes: LaneSelector | None,
    label: str = "",
    runs: list[int] | None = None,
    available: np.ndarray | None = None,
) -> DecisionKernel:
    """Replay stacked tapes ``(R, E, ...)`` with one policy (``None``: the oracle's pass).

    Returns the kernel, holding each lane's records and the oracle's best counts.
    ``available`` ``(R, E, A)``: who can be asked at each request (None: everyone,
    the study's model).
    """
    R, E, _ = tape.base.shape
    kernel = DecisionKernel(model, R, lanes, label, runs, capacity=E)
    kernel.check_subtasks(types)  # the whole block's at once, before any decision
    for e in range(E):
        kernel.decide(
            types[:, e],
            tape.base[:, e],
            tape.cost[:, e],
            tape.context[:, e],
            tape.policy_z[:, e],
            e,
            hours[e],
            None if noise is None else noise[:, e],
            None if available is None else available[:, e],
        )
    return kernel


def run_block(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> list[RunResult]:
    """Runs ``runs`` of a study-mode scenario in lockstep; one ``RunResult`` per run."""
    return list(iter_block(scenario, runs, model))


@dataclass(frozen=True)
class BlockWorld:
    """The worlds of a block of study-mode runs, read at the requests their robots raised.

    ``tape`` holds arrays ``(R, E, ...)`` (``R`` runs, ``E`` requests each); ``ticks``,
    ``robots`` and ``hours`` are the requests', the same in every run; ``available``
    ``(R, E, A)`` is None unless a world process changed who can be asked.
    """

    runs: list[int]
    seeds: list[int]
    ticks: np.ndarray
    robots: np.ndarray
    types: np.ndarray  # (R, E)
    tape: EventArrays
    noise: np.ndarray | None
    available: np.ndarray | None
    hours_per_tick: float

    @property
    def hours(self) -> list[float]:
        return (self.ticks * self.hours_per_tick).tolist()

    def run_tape(self, i: int) -> EventArrays:
        """Run ``i``'s own tape (views into the block's arrays)."""
        return EventArrays(*(getattr(self.tape, f)[i] for f in EventArrays.__slots__))


def simulate_block(scenario: Scenario, model: RequestModel, runs: list[int]) -> BlockWorld:
    """Each run's world on its SimPy calendar through the mission, then every run's
    requests read from its humans' histories into the block's stacked tape."""
    seeds = [run_seed(scenario.seed, r) for r in runs]
    histories, types, noises, conditions = [], [], [], []
    ticks = robots = None
    for seed in seeds:
        world = simulate_world(scenario, seed)
        run_ticks, run_robots, run_types = world.raised()
        if ticks is None:
            ticks, robots = run_ticks, run_robots
        elif not (np.array_equal(run_ticks, ticks) and np.array_equal(run_robots, robots)):
            # study mode's robots fail on their period whatever the world does
            raise RuntimeError(
                "study mode needs every run's robots to fail at the same ticks "
                "(a world process may change the world, not when robots fail)"
            )
        run_histories = world.histories()
        histories.append(run_histories)
        conditions.append(read_conditions(run_histories, ticks))
        types.append(run_types)
        noises.append(observation_noise(scenario, seed, len(ticks), model.n_actors))
        del world
    all_types = np.stack(types)
    adjust = None
    if scenario.drift is not None:

        def adjust(r: int, tape: EventArrays) -> EventArrays:
            return drifted(model, tape, ticks, types[r], seeds[r])

    # each run's tape goes straight into the block's arrays: one copy, not two
    stacked = block_tape(model, histories, ticks, all_types, adjust)
    del histories
    available = None
    if any(c is not None for c in conditions):
        # a world process changed who can be asked, or at what cost
        R, E, A = stacked.cost.shape
        available = np.ones((R, E, A), dtype=bool)
        for r, c in enumerate(conditions):
            if c is not None:
                available[r] = c[0]
                stacked.cost[r] += c[1]
        nobody = ~available.any(axis=2)
        if nobody.any():
            r, e = map(int, np.argwhere(nobody)[0])
            raise RuntimeError(
                f"run {runs[r]}, request {e} (hour {ticks[e] * scenario.clock.hours_per_tick:g}):"
                " no actor is available (a world process made every actor unavailable)"
            )
    return BlockWorld(
        list(runs),
        seeds,
        ticks,
        robots,
        all_types,
        stacked,
        None if noises[0] is None else np.stack(noises),
        available,
        scenario.clock.hours_per_tick,
    )


def iter_block(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> Iterator[RunResult]:
    """:func:`run_block`'s results one at a time, in run order.

    The whole block is simulated and decided at the first ``next``; each run's rows
    are then assembled as they are asked for, so a caller that writes and drops each
    run holds one run's columns at a time instead of the block's (255 MiB for 128
    runs of mars_sol, a quarter of the memory budget of ``--jobs 1``). Once every
    policy has decided, the tape is dropped but for what the rows read of it (its
    location codes, who is asleep, the shared context: 52 of its 388 bytes per
    request of four actors), and the records once the last run is assembled.
    """
    if scenario.failures.mode != "periodic":
        raise ValueError("the block engine runs study mode (failures.mode: periodic) only")
    model = model or RequestModel(scenario)
    block = simulate_block(scenario, model, runs)
    seeds, ticks, robots, all_types = block.seeds, block.ticks, block.robots, block.types
    per_policy = _decide(scenario, model, block)
    traced = runs.index(scenario.output.trace_run) if scenario.output.trace_run in runs else None
    codes, asleep, policy_z = block.tape.codes, block.tape.asleep, block.tape.policy_z
    #: the traced run's actor features, handed over (popped) with its rows
    states = {}
    if traced is not None:
        state = block.tape.state[traced]
        states[traced] = state.copy() if len(runs) > 1 else state  # not a view of the block's
        del state
    del block

    for i, (run, seed) in enumerate(zip(runs, seeds, strict=True)):
        # built by a call, not named here: the caller holds the only references to
        # the run's columns and trace (and can drop each as soon as it is written)
        yield _run_result(
            scenario,
            model,
            run,
            seed,
            PolicyRows(ticks, robots, all_types[i], codes[i], asleep[i], policy_z[i], {}),
            per_policy,
            i,
            i == len(runs) - 1,
            states.pop(i, None),
        )


def _run_result(
    scenario: Scenario,
    model: RequestModel,
    run: int,
    seed: int,
    requests: PolicyRows,
    per_policy: list[dict[str, np.ndarray]],
    i: int,
    last: bool,
    state: np.ndarray | None,
) -> RunResult:
    """Run ``i``'s result from its requests and each policy's records ``(R, E)`` of
    the block (emptied at the last run, so that only its rows hold what they need)."""
    rows = [
        dataclasses.replace(requests, records={k: v[i] for k, v in rec.items()}, state=state)
        for rec in per_policy
    ]
    if last:
        per_policy.clear()
    return RunResult(
        run,
        seed,
        assemble(scenario, model, run, seed, rows),
        trace(scenario, run, rows[0]) if state is not None else None,
    )


def _decide(
    scenario: Scenario, model: RequestModel, block: BlockWorld
) -> list[dict[str, np.ndarray]]:
    """Each policy's records ``(R, E)`` of the block (``DecisionKernel.records``), in
    scenario order; a policy's kernel is dropped once its records are taken."""
    runs, stacked, all_types = block.runs, block.tape, block.types
    noise, available, hours = block.noise, block.available, block.hours
    informed = [None] * len(runs)
    if needs_informed(scenario):
        informed = list(
            replay(model, stacked, all_types, hours, noise, None, available=available).best_counts
        )
    told = [knowledge(model, informed[r]) for r in range(len(runs))]
    per_policy = []
    for spec in scenario.policies:
        selector = registry.make(spec.name, spec.params)
        needs = getattr(selector, "requires", ())
        settings = [model.setting({k: kn[k] for k in needs}) for kn in told]
        hand_prior(selector, settings[0])
        rngs = [policy_stream(seed, spec.display) for seed in block.seeds]
        lanes = lanes_of(selector, settings, rngs)
        kernel = replay(
            model, stacked, all_types, hours, noise, lanes, spec.display, runs, available=available
        )
        per_policy.append(kernel.records(stacked))
        del kernel, lanes, selector
    return per_policy
