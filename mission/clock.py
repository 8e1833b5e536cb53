"""The sun/season clock (model-spec section 2): the shared context ``z(t)``.

``z`` is a pure function of time, so it is computed when read, for one tick or for
a whole array of ticks with the same arithmetic (the fast and the live engine must
agree to the last bit). The ``SolClock`` process only marks sol boundaries on the
event calendar, for processes that follow a daily timeline.
"""

from __future__ import annotations

import math

import numpy as np
import simpy

from mission.config import Clock


def environment(clock: Clock, ticks: np.ndarray) -> np.ndarray:
    """Shared context ``[e_s, e_l]`` at each tick, shape ``(len(ticks), 2)``."""
    ticks = np.asarray(ticks, dtype=np.float64)
    tph = clock.ticks_per_hour
    t = ticks + clock.start_day * clock.hours_per_day * tph
    ticks_per_sol = tph * clock.hours_per_day
    phi_s = np.mod(2.0 * math.pi * t / (ticks_per_sol * clock.days_per_year), 2.0 * math.pi)
    e_s = np.sin(phi_s)
    e_l = np.maximum((np.sin(2.0 * math.pi * t / ticks_per_sol) - e_s) / 2.0, 0.0)
    return np.stack([e_s, e_l], axis=-1)


class SolClock:
    """SimPy process that fires ``sol_started`` at the start of every sol."""

    def __init__(self, env: simpy.Environment, clock: Clock):
        self.env = env
        self.clock = clock
        self.sol = 0
        self.sol_started = env.event()
        env.process(self._run())

    def _run(self):
        ticks_per_sol = self.clock.ticks_per_hour * self.clock.hours_per_day
        offset = (self.clock.start_day % 1.0) * ticks_per_sol
        yield self.env.timeout(ticks_per_sol - offset if offset else ticks_per_sol)
        while True:
            self.sol += 1
            fired, self.sol_started = self.sol_started, self.env.event()
            fired.succeed(self.sol)
            yield self.env.timeout(ticks_per_sol)
