"""Study mode (``failures.mode: periodic``): a block of runs stepped in lockstep.

Help is instantaneous and only proficiency depends on the policy's choices, so the
world of a run is the same for every policy by construction (common random
numbers). Each run's humans are simulated once, each played alone
(``mission.world.simulate_world``), and their histories read at every failure tick
in one vectorised step (a *tape*, ``build_tape``). Every run of a study has the same failure ticks, so the tapes of a
block of runs stack into arrays with a leading run axis, and each policy replays
them through the decision kernel with one lane per run (``policies.lanes``):
request e of every run of the block, then request e + 1.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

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
from mission.ledger import hand_prior
from mission.world import policy_stream, run_seed, simulate_world, study_mode_failures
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
) -> DecisionKernel:
    """Replay stacked tapes ``(R, E, ...)`` with one policy (``None``: the oracle's pass).

    Returns the kernel, holding each lane's records and the oracle's best counts.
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
        )
    return kernel


def run_block(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> list[RunResult]:
    """Runs ``runs`` of a study-mode scenario in lockstep; one ``RunResult`` per run."""
    return list(iter_block(scenario, runs, model))


def iter_block(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> Iterator[RunResult]:
    """:func:`run_block`'s results one at a time, in run order.

    The whole block is simulated and decided at the first ``next``; each run's rows
    are then assembled as they are asked for, so a caller that writes and drops each
    run holds one run's columns at a time instead of the block's (255 MiB for 128
    runs of mars_sol, a quarter of the memory budget of ``--jobs 1``).
    """
    if scenario.failures.mode != "periodic":
        raise ValueError("the block engine runs study mode (failures.mode: periodic) only")
    model = model or RequestModel(scenario)
    seeds = [run_seed(scenario.seed, r) for r in runs]
    worlds, types, noises = [], [], []
    ticks = robots = None
    for seed in seeds:
        ticks, robots, run_types = study_mode_failures(scenario, seed)
        worlds.append(simulate_world(scenario, seed, scenario.clock.duration_ticks))
        types.append(run_types)
        noises.append(observation_noise(scenario, seed, len(ticks), model.n_actors))
    all_types = np.stack(types)
    adjust = None
    if scenario.drift is not None:

        def adjust(r: int, tape: EventArrays) -> EventArrays:
            return drifted(model, tape, ticks, types[r], seeds[r])

    # each run's tape goes straight into the block's arrays: one copy, not two
    stacked = block_tape(model, worlds, ticks, all_types, adjust)
    del worlds
    tapes = [
        EventArrays(*(getattr(stacked, f)[i] for f in EventArrays.__slots__))
        for i in range(len(runs))
    ]
    noise = None if noises[0] is None else np.stack(noises)
    hours = (ticks * scenario.clock.hours_per_tick).tolist()

    informed = [None] * len(runs)
    if needs_informed(scenario):
        informed = list(replay(model, stacked, all_types, hours, noise, None).best_counts)
    told = [knowledge(model, informed[r]) for r in range(len(runs))]
    per_policy = []
    for spec in scenario.policies:
        selector = registry.make(spec.name, spec.params)
        needs = getattr(selector, "requires", ())
        settings = [model.setting({k: kn[k] for k in needs}) for kn in told]
        hand_prior(selector, settings[0])
        rngs = [policy_stream(seed, spec.display) for seed in seeds]
        lanes = lanes_of(selector, settings, rngs)
        kernel = replay(model, stacked, all_types, hours, noise, lanes, spec.display, runs)
        per_policy.append(kernel.records(stacked))

    for i, (run, seed) in enumerate(zip(runs, seeds, strict=True)):
        rows = [
            PolicyRows(ticks, robots, types[i], tapes[i], {k: v[i] for k, v in rec.items()})
            for rec in per_policy
        ]
        columns = assemble(scenario, model, run, seed, rows)
        run_trace = (
            trace(scenario, run, ticks, tapes[i]) if scenario.output.trace_run == run else None
        )
        yield RunResult(run, seed, columns, run_trace)
