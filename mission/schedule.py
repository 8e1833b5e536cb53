"""Crew who follow a daily timeline (``schedule:``) instead of the Markov chain.

The timeline is deterministic, so a scheduled crew member draws nothing from the
location stream; meals and stress stay random exactly as for Markov crew. A
location change still counts as a stress event and waking still resets
``time_awake`` (``Human._move``), so the reward model reads them the same way.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numpy as np
import simpy

from mission.actors import CREW_LOCATIONS, Human
from mission.config import Scenario, Schedule


def follows_schedule(scenario: Scenario, name: str) -> bool:
    """Whether crew member ``name`` takes their location from ``scenario.schedule``."""
    s = scenario.schedule
    return s is not None and (s.crew is None or name in s.crew)


def location_at(schedule: Schedule, hours_per_day: float, offset_hours: float, hour: float) -> int:
    """Location code at mission hour ``hour`` for a crew member with this offset."""
    local = (hour - offset_hours) % hours_per_day
    code = CREW_LOCATIONS.index(schedule.timeline[-1].location)  # wraps from last sol
    for entry in schedule.timeline:
        if entry.start_hour <= local:
            code = CREW_LOCATIONS.index(entry.location)
    return code


def boundaries(
    schedule: Schedule, hours_per_day: float, offset_hours: float
) -> Iterator[tuple[float, int]]:
    """``(mission hour, location code)`` of every timeline entry after hour 0, in order.

    Times are computed from the sol index, not by adding delays, so that rounding
    does not accumulate over a long mission.
    """
    sol = math.floor(-offset_hours / hours_per_day)
    while True:
        start = offset_hours + sol * hours_per_day
        for entry in schedule.timeline:
            hour = start + entry.start_hour
            if hour > 0:
                yield hour, CREW_LOCATIONS.index(entry.location)
        sol += 1


class ScheduledCrew(Human):
    """A crew member whose location follows the scenario's daily timeline."""

    kind = "crew"

    def __init__(
        self,
        env: simpy.Environment,
        name: str,
        scenario: Scenario,
        meal_rng: np.random.Generator,
        stress_rng: np.random.Generator,
    ):
        schedule = scenario.schedule
        assert schedule is not None
        self.schedule = schedule
        # the crew's day, not the body's: a lunar crew keeps a 24-hour timeline
        self.hours_per_day = scenario.clock.crew_day
        self.offset_hours = float(schedule.offset_hours.get(name, 0.0))
        start = location_at(schedule, self.hours_per_day, self.offset_hours, 0.0)
        super().__init__(env, name, scenario, start, meal_rng, stress_rng)
        env.process(self._step_locations())

    def location_steps(self) -> Iterator[tuple[float, int | None]]:
        """A step per timeline entry; None where the entry keeps the location."""
        # the process's own clock: on the calendar env.now is this same sum of delays
        now, here = 0.0, self.location
        for hour, code in boundaries(self.schedule, self.hours_per_day, self.offset_hours):
            delay = max(hour * self.ticks_per_hour - now, 0.0)
            now = now + delay
            moved = code != here
            here = code
            yield delay, code if moved else None
