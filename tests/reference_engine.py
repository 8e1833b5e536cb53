"""The live engine, kept as a reference for the lockstep engine (tests only).

Robots are SimPy processes that raise failures on the calendar; each request is
resolved when it happens, from the humans' current state, and each policy gets its
own world. In study mode it must give the lockstep engine's ledger byte for byte:
it reaches the same numbers by another road (no tape, no lanes, one request at a
time), so an agreement says the tape and the lanes change nothing.
"""

from __future__ import annotations

import numpy as np
import simpy

from mission.actors import states_now
from mission.config import Scenario
from mission.drift import DriftPath
from mission.engine.kernel import OnlineDecisions
from mission.engine.model import (
    RequestModel,
    knowledge,
    make_selector,
    needs_informed,
    observation_noise,
)
from mission.engine.rows import PolicyRows, RunResult, assemble, trace
from mission.world import World, run_seed, study_mode_failures


class StudyModeRobot:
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


def run_live(scenario: Scenario, run: int, model: RequestModel | None = None) -> RunResult:
    """Each policy in its own SimPy world, requests resolved live."""
    model = model or RequestModel(scenario)
    seed = run_seed(scenario.seed, run)
    ticks_all, robots_all, types_all = study_mode_failures(scenario, seed)
    noise = observation_noise(scenario, seed, len(ticks_all), model.n_actors)
    hpt = scenario.clock.hours_per_tick
    drift_path = None if scenario.drift is None else DriftPath(scenario, model.population, seed)

    def live(decisions: OnlineDecisions) -> OnlineDecisions:
        world = World(scenario, seed)
        counter = iter(range(len(ticks_all)))

        def dispatch(robot: int, subtask: int) -> None:
            e = next(counter)
            now = world.env.now
            codes, state = states_now(world.humans, now)
            weights = None if drift_path is None else drift_path.weights([now], [subtask])
            arrays = model.event_arrays(
                np.array([now]), codes[None], state[None], np.array([subtask]), weights=weights
            )
            decisions.assign(
                e, subtask, arrays, 0, now * hpt, noise=None if noise is None else noise[e]
            )

        for r in range(len(scenario.failures.robots)):
            mine = robots_all == r
            StudyModeRobot(
                world.env,
                r,
                zip(ticks_all[mine].tolist(), types_all[mine].tolist(), strict=True),
                dispatch,
            )
        world.run_until(scenario.clock.duration_ticks)
        return decisions

    informed = None
    if needs_informed(scenario):
        informed = live(OnlineDecisions(model, None, omniscient=True)).best_counts
    told = knowledge(model, informed)
    rows = []
    for p in range(len(scenario.policies)):
        selector = make_selector(scenario, model, p, seed, told)
        label = scenario.policies[p].display
        decisions = live(OnlineDecisions(model, selector, label=label, run=run))
        rows.append(
            PolicyRows(ticks_all, robots_all, types_all, decisions.tape(), decisions.columns())
        )
    columns = assemble(scenario, model, run, seed, rows)
    run_trace = None
    if scenario.output.trace_run == run and rows:
        run_trace = trace(scenario, run, ticks_all, rows[-1].tape)
    return RunResult(run, seed, columns, run_trace)
