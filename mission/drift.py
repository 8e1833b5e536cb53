"""Drifting humans (``drift:``): the hidden reward weights change during a run.

The path of every weight ``w_vj`` is drawn once per run from its own stream (the
``DRIFT`` key), on a grid of ``step_hours``, so every policy of a run faces the
same drift (common random numbers) whatever its events' times. Policies are not
told: a stationary learner keeps averaging over the old weights, which is where a
discounted one should win.

Baseline safety: nothing here runs unless the scenario has a ``drift`` block, and
``RequestModel.event_arrays`` takes the population's fixed weights when given none.
"""

from __future__ import annotations

import math

import numpy as np

from mission.config import Scenario
from mission.engine.model import EventArrays, RequestModel
from mission.rewards import Population
from mission.world import DRIFT, stream


class DriftPath:
    """Reward weights of one run over time.

    ``grid[k]`` ``(actors, subtasks, 6)`` holds from hour ``hours[k]`` until the
    next breakpoint. Breakpoints are every ``step_hours`` (where each weight gets
    ``N(0, sd_per_sol^2 * step_hours / hours_per_day)`` added, then is clipped to
    [0, 1]) and the exact time of each ``DriftStep`` (sol ``s`` starts at hour
    ``s * hours_per_day``). An event exactly at a breakpoint sees the new weights.
    """

    def __init__(
        self, scenario: Scenario, population: Population, seed: int, tail_hours: float = 48.0
    ):
        drift = scenario.drift
        assert drift is not None
        clock = scenario.clock
        self.hours_per_tick = clock.hours_per_tick
        # task-mode help can end after the mission; the tail keeps the walk going
        end = clock.mission_hours + tail_hours
        n_walk = int(math.ceil(end / drift.step_hours)) + 1
        events: dict[float, list] = {g * drift.step_hours: [] for g in range(n_walk)}
        for step in drift.steps:
            # a step's sol and the walk's rate count the crew's days (drift is the
            # humans'): on Mars the sol, on the Moon 24 hours
            events.setdefault(step.sol * clock.crew_day, []).append(step)
        walk_at = {g * drift.step_hours for g in range(1, n_walk)}
        rng = stream(seed, DRIFT)
        sd = drift.sd_per_sol * math.sqrt(drift.step_hours / clock.crew_day)
        names = scenario.actor_names
        shape = population.weights.shape
        hours = sorted(events)
        grid = np.empty((len(hours), *shape))
        w = population.weights.copy()
        for k, hour in enumerate(hours):
            if hour in walk_at and sd > 0:
                w = np.clip(w + rng.normal(0.0, sd, size=shape), 0.0, 1.0)
            for step in events[hour]:
                a = names.index(step.actor)
                if step.change == "scale":
                    w[a] = np.clip(w[a] * step.scale, 0.0, 1.0)
                else:
                    s, f = population.successes[a], population.failures[a]
                    w[a] = rng.beta(s[:, None], f[:, None], size=shape[1:])
            grid[k] = w
        self.hours = np.array(hours)
        self.grid = grid

    def weights(self, ticks: np.ndarray, types: np.ndarray) -> np.ndarray:
        """Weights ``(n, actors, 6)`` for requests at ``ticks`` of ``types``."""
        hours = np.asarray(ticks, dtype=float) * self.hours_per_tick
        k = np.searchsorted(self.hours, hours, side="right") - 1
        k = np.clip(k, 0, len(self.grid) - 1)
        return self.grid[k, :, np.asarray(types), :]


def drifted(
    model: RequestModel,
    tape: EventArrays,
    ticks: np.ndarray,
    types: np.ndarray,
    seed: int,
    path: DriftPath | None = None,
) -> EventArrays:
    """The same requests' arrays with each event's drifted weights."""
    path = path or DriftPath(model.scenario, model.population, seed)
    weights = path.weights(ticks, types)
    return model.event_arrays(ticks, tape.codes, tape.state, types, weights=weights)
