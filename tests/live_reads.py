"""The world read live, on the calendar, at each request as the robot raises it.

The lockstep engine reads the humans' recorded histories at the raised requests after
the run (``read_histories``, one vectorised step); this reads each human's present
state (``states_now``) at the instant of each request instead, inside the run: two
roads to the same tape, so an agreement says the recorded histories miss nothing.
"""

from __future__ import annotations

import numpy as np

from mission.actors import states_now
from mission.drift import DriftPath
from mission.engine.model import EventArrays, RequestModel, concat_arrays
from mission.world import World


class _ReadOnRaise(list):
    def __init__(self, world: World, model: RequestModel, drift: DriftPath | None):
        super().__init__()
        self.world, self.model, self.drift = world, model, drift
        self.arrays: list[EventArrays] = []

    def append(self, request: tuple[float, int, int]) -> None:
        super().append(request)
        tick, _, subtask = request
        codes, state = states_now(self.world.humans, tick)
        weights = None if self.drift is None else self.drift.weights([tick], [subtask])
        self.arrays.append(
            self.model.event_arrays(
                np.array([tick]), codes[None], state[None], np.array([subtask]), weights=weights
            )
        )


def live_tape(scenario, model: RequestModel, seed: int) -> EventArrays:
    """Run ``seed``'s requests, each read when it was raised."""
    world = World(scenario, seed)
    drift = None if scenario.drift is None else DriftPath(scenario, model.population, seed)
    reads = _ReadOnRaise(world, model, drift)
    world.requests = reads
    world.run_until(scenario.clock.duration_ticks)
    return concat_arrays(reads.arrays)
