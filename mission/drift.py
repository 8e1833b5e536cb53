"""Drifting humans (``drift:``): the hidden reward weights change during a run.

The path of every weight ``w_vj`` is drawn once per run from its own stream (the
``DRIFT`` key), on a grid of ``step_hours``, so every policy of a run faces the
same drift (common random numbers) whatever its events' times. Policies are not
told: a stationary learner keeps averaging over the old weights, which is where a
discounted one should win.

Baseline safety: nothing here runs unless the scenario has a ``drift`` block, and
``Model.event_arrays`` takes the population's fixed weights when given none.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mission.rewards import Population
from mission.scenario import Scenario
from mission.world import DRIFT, stream

if TYPE_CHECKING:
    from mission.run import EventArrays, Model


class DriftPath:
    """Reward weights of one run over time: ``(grid, actors, subtasks, 6)``.

    Grid point ``g`` holds the weights from hour ``g * step_hours`` on. Each step
    adds ``N(0, sd_per_sol^2 * step_hours / hours_per_day)`` to every weight, then
    clips to [0, 1]; a ``DriftStep`` at sol ``s`` applies from the first grid point
    at or after hour ``s * hours_per_day``.
    """

    def __init__(
        self, scenario: Scenario, population: Population, seed: int, tail_hours: float = 48.0
    ):
        drift = scenario.drift
        assert drift is not None
        clock = scenario.clock
        self.step_ticks = drift.step_hours * clock.ticks_per_hour
        # task-mode help can end after the mission; the tail keeps indices in range
        hours = clock.duration_days * clock.hours_per_day + tail_hours
        n = int(math.ceil(hours / drift.step_hours)) + 1
        rng = stream(seed, DRIFT)
        sd = drift.sd_per_sol * math.sqrt(drift.step_hours / clock.hours_per_day)
        names = scenario.actor_names
        at: dict[int, list] = {}
        for step in drift.steps:
            g = int(math.ceil(step.sol * clock.hours_per_day / drift.step_hours - 1e-9))
            at.setdefault(g, []).append(step)
        shape = population.weights.shape
        grid = np.empty((n, *shape))
        w = population.weights.copy()
        for g in range(n):
            if g > 0 and sd > 0:
                w = np.clip(w + rng.normal(0.0, sd, size=shape), 0.0, 1.0)
            for step in at.get(g, ()):
                a = names.index(step.actor)
                if step.change == "scale":
                    w[a] = np.clip(w[a] * step.scale, 0.0, 1.0)
                else:
                    s, f = population.successes[a], population.failures[a]
                    w[a] = rng.beta(s[:, None], f[:, None], size=shape[1:])
            grid[g] = w
        self.grid = grid

    def weights(self, ticks: np.ndarray, types: np.ndarray) -> np.ndarray:
        """Weights ``(n, actors, 6)`` for requests at ``ticks`` of ``types``."""
        g = np.floor(np.asarray(ticks, dtype=float) / self.step_ticks + 1e-9).astype(np.int64)
        g = np.clip(g, 0, len(self.grid) - 1)
        return self.grid[g, :, np.asarray(types), :]


def drifted(
    model: Model,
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
