"""Crew members and ground controllers as SimPy processes (model-spec section 3).

Each human runs three processes on the shared calendar: location (a Markov chain
sampled by holding times for crew, duty shifts for controllers), meals and stress
events. Nothing wakes on every tick: state that changes continuously (time awake,
time in location, time since food, stress decay) is derived from the times of the
last events when read, by one function (``derive_states``), for the humans' current
events at one tick (``states_now``) or for an array of ticks from the recorded history
(``History.states_at``; ``read_histories`` for many humans at once).

Ordering within a tick: world events are scheduled with SimPy's URGENT priority and
robots raise failures with NORMAL priority, so a location change, meal or stress
event in a tick takes effect before a failure raised in the same tick.
"""

from __future__ import annotations

from bisect import bisect_right
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np
import simpy
from simpy.events import URGENT

from mission.config import CREW_LOCATIONS, GROUND_LOCATIONS, Scenario

#: every location code, crew first; index = code
LOCATIONS = (*CREW_LOCATIONS, *GROUND_LOCATIONS)
SLEEPING, HABITAT, EVA, ON_DUTY, OFF_DUTY = range(5)
ASLEEP_CODES = (SLEEPING, OFF_DUTY)


class UrgentTimeout(simpy.Event):
    """A timeout processed before NORMAL events of the same instant."""

    def __init__(self, env: simpy.Environment, delay: float):
        super().__init__(env)
        self._ok = True
        self._value = None
        env.schedule(self, URGENT, delay)


def _succeed_urgently(event: simpy.Event) -> None:
    event._ok = True
    event._value = None
    event.env.schedule(event, URGENT)


def decayed_stress(level: float, since: float, tick: float, decay: float) -> float:
    """Stress ``level`` set at ``since``, decayed linearly to ``tick`` (never below 0)."""
    return max(level - decay * (tick - since), 0.0)


def location_code(location: int | str) -> int:
    """A location's code from its name (``"habitat"``) or its code."""
    if isinstance(location, str):
        if location not in LOCATIONS:
            raise ValueError(f"unknown location {location!r} (expected one of {LOCATIONS})")
        return LOCATIONS.index(location)
    return int(location)


@dataclass(frozen=True, slots=True)
class ActorState:
    """One human's state at one instant, in hours (stress in units)."""

    location: int
    time_awake: float
    time_in_location: float
    time_since_food: float
    stress: float

    @property
    def asleep(self) -> bool:
        return self.location in ASLEEP_CODES


class Human:
    """State and history common to crew and controllers."""

    kind: str

    def __init__(
        self,
        env: simpy.Environment,
        name: str,
        scenario: Scenario,
        location: int,
        meal_rng: np.random.Generator,
        stress_rng: np.random.Generator,
    ):
        h = scenario.humans
        self.env = env
        self.name = name
        self.hours_per_tick = scenario.clock.hours_per_tick
        self.ticks_per_hour = scenario.clock.ticks_per_hour
        self.meal_mean_ticks = h.meal_mean_hours * self.ticks_per_hour
        self.stress_mean_ticks = h.stress_mean_hours * self.ticks_per_hour
        self.stress_decay = h.stress_decay_per_tick
        self.stress_step = h.stress_per_change
        self.meal_rng = meal_rng
        self.stress_rng = stress_rng
        # current state, as event times (ticks)
        self.location = location
        self.awake = location not in ASLEEP_CODES
        self.location_since = 0.0
        self.awake_since = 0.0
        self.last_meal = 0.0
        self.stress_level = 0.0
        self.stress_since = 0.0
        self._woke = env.event()
        # what a world process may set (mission.processes): whether the human can be
        # asked at all, a cost added to asking them, and locations they may not enter
        self.available = True
        self.extra_cost = 0.0
        self.barred: frozenset[int] = frozenset()
        #: called after every change of ``available`` or ``extra_cost`` (task mode's
        #: dispatcher serves its queue when an actor becomes available again)
        self.on_condition_change: list = []
        # history, for vectorised reads
        self.location_log: list[tuple[float, int, float]] = [(0.0, location, 0.0)]
        self.meal_log: list[float] = [0.0]
        self.stress_log: list[tuple[float, float]] = [(0.0, 0.0)]
        self.condition_log: list[tuple[float, bool, float]] = [(0.0, True, 0.0)]
        env.process(self._meals())
        env.process(self._stress_events())

    # -- what a world process may do ----------------------------------------------------
    #: a location's code from its name (``"eva"``), as ``self.location`` holds it
    location_code = staticmethod(location_code)

    def move_to(self, location: int | str) -> None:
        """Move now (a stress event, as every move), unless already there."""
        code = location_code(location)
        if code != self.location:
            self._move(code)

    def bar(self, *locations: int | str) -> None:
        """Forbid entering ``locations`` from now on: a move the human's own process
        draws into one is not made (the draw is still taken, so no other number
        moves), and the human stays where they are. Staying is not leaving: move
        the human out with ``move_to`` if they are there already."""
        self.barred = self.barred | {location_code(x) for x in locations}

    def allow(self, *locations: int | str) -> None:
        """Lift ``bar`` for ``locations`` (every location when none is given)."""
        codes = {location_code(x) for x in locations}
        self.barred = self.barred - codes if codes else frozenset()

    def set_condition(self, available: bool | None = None, extra_cost: float | None = None) -> None:
        """Whether the human can be asked from now on, and the cost added to asking
        them (reward units, >= 0); None leaves a value as it is."""
        if available is not None:
            self.available = bool(available)
        if extra_cost is not None:
            cost = float(extra_cost)
            if not (cost >= 0.0 and np.isfinite(cost)):
                raise ValueError(f"extra_cost must be finite and >= 0 (got {extra_cost!r})")
            self.extra_cost = cost
        self.condition_log.append((self.env.now, self.available, self.extra_cost))
        for notify in self.on_condition_change:
            notify()

    # -- lazy reads ---------------------------------------------------------------------
    def stress_at(self, tick: float) -> float:
        return decayed_stress(self.stress_level, self.stress_since, tick, self.stress_decay)

    def state_at(self, tick: float) -> ActorState:
        """State at ``tick`` (not before the last event): ``states_now`` of this human alone."""
        codes, state = states_now([self], tick)
        return ActorState(int(codes[0]), *(float(v) for v in state[0]))

    # -- events -------------------------------------------------------------------------
    def _add_stress(self, tick: float) -> None:
        self.stress_level = self.stress_at(tick) + self.stress_step
        self.stress_since = tick
        self.stress_log.append((tick, self.stress_level))

    def _move(self, new_location: int) -> None:
        now = self.env.now
        was_awake = self.awake
        self.location = new_location
        self.location_since = now
        self.awake = new_location not in ASLEEP_CODES
        if self.awake and not was_awake:
            self.awake_since = now
            woke, self._woke = self._woke, self.env.event()
            _succeed_urgently(woke)
        self._add_stress(now)
        self.location_log.append((now, new_location, self.awake_since if self.awake else np.nan))

    def _meals(self):
        """Meals after exponential gaps; one due while asleep waits for waking."""
        while True:
            yield UrgentTimeout(self.env, self.meal_rng.exponential(self.meal_mean_ticks))
            if not self.awake:
                yield self._woke
            self.last_meal = self.env.now
            self.meal_log.append(self.env.now)

    def _stress_events(self):
        """Poisson stress events, independent of location."""
        while True:
            yield UrgentTimeout(self.env, self.stress_rng.exponential(self.stress_mean_ticks))
            self._add_stress(self.env.now)

    def history(self) -> History:
        return History.from_human(self)

    def location_steps(self) -> Iterator[tuple[float, int | None]] | None:
        """The location changes as ``(delay in ticks, new location)``, from the start
        (new location None: the process wakes and stays).

        None for a human without its own location process; a subclass that has one
        runs it on the calendar by starting ``_step_locations``.
        """
        return None

    def _step_locations(self):
        """The location process: ``location_steps`` played on the calendar (a move
        into a ``barred`` location, or to where the human already is, is not made)."""
        for delay, code in self.location_steps():
            yield UrgentTimeout(self.env, delay)
            if code is not None and code != self.location and code not in self.barred:
                self._move(code)


class CrewMember(Human):
    """Local crew: location is a Markov chain over sleeping/habitat/eva, one step per tick.

    Instead of stepping every tick, the process samples how long the current state
    lasts (geometric in ticks with parameter ``1 - p_stay``) and then the next state
    from the row's off-diagonal entries renormalised: the same chain, far fewer events.
    """

    kind = "crew"

    def __init__(
        self,
        env: simpy.Environment,
        name: str,
        scenario: Scenario,
        transitions: np.ndarray,
        initial_location: int,
        location_rng: np.random.Generator,
        meal_rng: np.random.Generator,
        stress_rng: np.random.Generator,
    ):
        super().__init__(env, name, scenario, initial_location, meal_rng, stress_rng)
        self.transitions = transitions
        self.location_rng = location_rng
        env.process(self._step_locations())

    def location_steps(self) -> Iterator[tuple[float, int]]:
        P = self.transitions
        rng = self.location_rng
        # each state's leaving probability and next-state distribution, once per run
        # rather than once per move (a handful of numpy calls each); bisect on a list
        # finds what np.searchsorted(side="right") finds, without a numpy call per move
        leave, cumulative = [], []
        for here in range(len(P)):
            row = P[here].copy()
            row[here] = 0.0
            leave.append(1.0 - P[here, here])
            cumulative.append(np.cumsum(row / row.sum()).tolist() if leave[-1] > 0.0 else None)
        last = len(P) - 1
        while True:
            # where the human is now, which a world process may have changed
            here = self.location
            p_leave = leave[here]
            if p_leave <= 0.0:
                return  # absorbing state
            delay = float(rng.geometric(p_leave))
            c = cumulative[here]
            yield delay, min(bisect_right(c, rng.random() * c[-1]), last)


class GroundController(Human):
    """Ground controller: ``on_duty_hours`` on, ``off_duty_hours`` off, repeating.

    ``phase_hours`` is how far into its cycle (which starts on duty) the controller
    is at t = 0. Every clock reads 0 at t = 0 whatever the phase (model-spec section 3).
    """

    kind = "ground"

    def __init__(
        self,
        env: simpy.Environment,
        name: str,
        scenario: Scenario,
        phase_hours: float,
        meal_rng: np.random.Generator,
        stress_rng: np.random.Generator,
    ):
        g = scenario.ground
        cycle = g.cycle_hours
        phase = phase_hours % cycle
        on_duty = phase < g.on_duty_hours
        super().__init__(
            env, name, scenario, ON_DUTY if on_duty else OFF_DUTY, meal_rng, stress_rng
        )
        self.phase_hours = phase
        first = (g.on_duty_hours - phase) if on_duty else (cycle - phase)
        self.on_ticks = g.on_duty_hours * self.ticks_per_hour
        self.off_ticks = g.off_duty_hours * self.ticks_per_hour
        self.first_change = first * self.ticks_per_hour
        env.process(self._step_locations())

    def location_steps(self) -> Iterator[tuple[float, int]]:
        here, delay = self.location, self.first_change
        while True:
            here = ON_DUTY if here == OFF_DUTY else OFF_DUTY
            yield delay, here
            delay = self.on_ticks if here == ON_DUTY else self.off_ticks


@dataclass(frozen=True, slots=True)
class History:
    """One human's recorded event history, for reading states at many ticks at once."""

    name: str
    kind: str
    location_ticks: np.ndarray
    location_codes: np.ndarray
    awake_since: np.ndarray  # NaN while asleep / off duty
    meal_ticks: np.ndarray
    stress_ticks: np.ndarray
    stress_levels: np.ndarray
    stress_decay: float
    hours_per_tick: float
    #: when a world process changed the human's ``available`` / ``extra_cost``
    condition_ticks: np.ndarray
    available: np.ndarray
    extra_cost: np.ndarray

    @classmethod
    def from_human(cls, human: Human) -> History:
        """The arrays of ``human``'s event logs."""
        ticks, codes, awake_since = zip(*human.location_log, strict=True)
        stress_ticks, stress_levels = zip(*human.stress_log, strict=True)
        condition_ticks, available, extra_cost = zip(*human.condition_log, strict=True)
        codes = np.array(codes, dtype=np.int64)
        asleep = codes == ASLEEP_CODES[0]
        for code in ASLEEP_CODES[1:]:  # np.isin costs tens of microseconds per call
            asleep |= codes == code
        return cls(
            name=human.name,
            kind=human.kind,
            location_ticks=np.array(ticks, dtype=float),
            location_codes=codes,
            awake_since=np.where(asleep, np.nan, np.array(awake_since, dtype=float)),
            meal_ticks=np.array(human.meal_log, dtype=float),
            stress_ticks=np.array(stress_ticks, dtype=float),
            stress_levels=np.array(stress_levels, dtype=float),
            stress_decay=human.stress_decay,
            hours_per_tick=human.hours_per_tick,
            condition_ticks=np.array(condition_ticks, dtype=float),
            available=np.array(available, dtype=bool),
            extra_cost=np.array(extra_cost, dtype=float),
        )

    @property
    def conditions_changed(self) -> bool:
        """Whether a world process ever set this human's conditions."""
        return len(self.condition_ticks) > 1

    def states_at(self, ticks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Location codes ``(E,)`` and reward features ``(E, 4)`` at each tick.

        Events at a tick count as before that tick's failure (``side='right'``).
        """
        i = np.searchsorted(self.location_ticks, ticks, side="right") - 1
        m = np.searchsorted(self.meal_ticks, ticks, side="right") - 1
        s = np.searchsorted(self.stress_ticks, ticks, side="right") - 1
        state = derive_states(
            ticks,
            self.location_ticks[i],
            self.awake_since[i],
            self.meal_ticks[m],
            self.stress_ticks[s],
            self.stress_levels[s],
            self.stress_decay,
            self.hours_per_tick,
        )
        return self.location_codes[i], state


def derive_states(
    ticks: np.ndarray | float,
    location_since: np.ndarray,
    awake_since: np.ndarray,
    last_meal: np.ndarray,
    stress_since: np.ndarray,
    stress_level: np.ndarray,
    stress_decay: np.ndarray | float,
    hours_per_tick: float,
) -> np.ndarray:
    """Reward features ``(..., 4)`` at ``ticks`` from the times of the last events.

    The only place the continuous state is computed: the live read of one instant
    and the read of a recorded history at many ticks both come here, so they agree
    to the last bit. ``awake_since`` is NaN while asleep or off duty.
    """
    h = hours_per_tick
    awake = ~np.isnan(awake_since)
    time_awake = np.where(awake, (ticks - np.where(awake, awake_since, 0.0)) * h, 0.0)
    time_in_location = (ticks - location_since) * h
    time_since_food = (ticks - last_meal) * h
    stress = np.maximum(stress_level - stress_decay * (ticks - stress_since), 0.0)
    return np.stack([time_awake, time_in_location, time_since_food, stress], axis=-1)


def read_histories(
    histories: Sequence[History], ticks: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Location codes ``(E, A)`` and reward features ``(E, A, 4)`` of every history at ``ticks``.

    ``History.states_at`` of each history side by side, the same numbers, for ticks in
    ascending order (a study's failure ticks): every entry of every history is placed
    at the first tick it is in force for, in one binary search of the ticks, and a
    running count per history gives, at each tick, its last entry at or before the
    tick (``searchsorted(side="right") - 1``). A few numpy calls for all the humans,
    rather than three binary searches of every tick and a dozen calls per human.
    """
    ticks = np.asarray(ticks, dtype=float)
    E, A = len(ticks), len(histories)
    if E > 1 and (ticks[1:] < ticks[:-1]).any():
        raise ValueError("read_histories needs the ticks in ascending order")
    if A == 0:
        return np.empty((E, 0), dtype=np.int64), np.empty((E, 0, 4))

    def last(times: list[np.ndarray]) -> np.ndarray:
        """Per tick and history, the flat index into ``concatenate(times)`` of the entry in force."""
        lengths = [len(t) for t in times]
        # entry k of history a is in force from tick index first[k] on
        first = np.searchsorted(ticks, np.concatenate(times), side="left")
        first += np.repeat(np.arange(A) * (E + 1), lengths)
        counts = np.bincount(first, minlength=A * (E + 1)).reshape(A, E + 1)[:, :E]
        counts.cumsum(axis=1, out=counts)
        counts += (np.cumsum(lengths) - lengths - 1)[:, None]  # + the history's offset, - 1
        return np.ascontiguousarray(counts.T)  # (E, A): the gathered arrays come out C-ordered

    cat = np.concatenate
    at = last([h.location_ticks for h in histories])
    meal = last([h.meal_ticks for h in histories])
    stress = last([h.stress_ticks for h in histories])
    state = derive_states(
        ticks[:, None],
        cat([h.location_ticks for h in histories])[at],
        cat([h.awake_since for h in histories])[at],
        cat([h.meal_ticks for h in histories])[meal],
        cat([h.stress_ticks for h in histories])[stress],
        cat([h.stress_levels for h in histories])[stress],
        np.array([h.stress_decay for h in histories]),
        histories[0].hours_per_tick,
    )
    return cat([h.location_codes for h in histories])[at], state


def read_conditions(
    histories: Sequence[History], ticks: np.ndarray
) -> tuple[np.ndarray, np.ndarray] | None:
    """Availability ``(E, A)`` and extra cost ``(E, A)`` of every history at ``ticks``,
    or None where no world process changed any (the study's model: all available,
    nothing added). A change at a tick is in force for a request at that tick."""
    if not any(h.conditions_changed for h in histories):
        return None
    ticks = np.asarray(ticks, dtype=float)
    available = np.empty((len(ticks), len(histories)), dtype=bool)
    extra = np.empty((len(ticks), len(histories)))
    for a, h in enumerate(histories):
        i = np.searchsorted(h.condition_ticks, ticks, side="right") - 1
        available[:, a] = h.available[i]
        extra[:, a] = h.extra_cost[i]
    return available, extra


def states_now(humans: list[Human], tick: float) -> tuple[np.ndarray, np.ndarray]:
    """Location codes ``(A,)`` and reward features ``(A, 4)`` of ``humans`` at ``tick``.

    ``tick`` must not be before any human's last event (the calendar's present).
    """
    codes = np.array([x.location for x in humans], dtype=np.int64)
    # every human's event times in one array: one numpy call per read, not one per field
    times = np.array(
        [
            (
                x.location_since,
                x.awake_since if x.awake else np.nan,
                x.last_meal,
                x.stress_since,
                x.stress_level,
                x.stress_decay,
            )
            for x in humans
        ],
        dtype=float,
    ).reshape(len(humans), 6)
    state = derive_states(
        tick,
        times[:, 0],
        times[:, 1],
        times[:, 2],
        times[:, 3],
        times[:, 4],
        times[:, 5],
        humans[0].hours_per_tick if humans else 1.0,
    )
    return codes, state
