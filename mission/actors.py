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


def _gaps(rng: np.random.Generator, mean: float, end: float) -> Iterator[float]:
    """``rng.exponential(mean)`` again and again, drawn in blocks: the same numbers
    (a block is its draws one after the other), a numpy call per block, not per gap."""
    size = int(end / mean) + 16
    while True:
        yield from rng.exponential(mean, size=size).tolist()


def decayed_stress(level: float, since: float, tick: float, decay: float) -> float:
    """Stress ``level`` set at ``since``, decayed linearly to ``tick`` (never below 0):
    the one rule for both the calendar's humans and ``Human.history_alone``."""
    return max(level - decay * (tick - since), 0.0)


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
        # history, for vectorised reads
        self.location_log: list[tuple[float, int, float]] = [(0.0, location, 0.0)]
        self.meal_log: list[float] = [0.0]
        self.stress_log: list[tuple[float, float]] = [(0.0, 0.0)]
        env.process(self._meals())
        env.process(self._stress_events())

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

    def history_alone(self, end: float) -> History:
        """The history this human's processes record on a calendar run to ``end``
        (events before ``end``), played without the calendar; ``self`` must be fresh.

        In study mode nothing acts on a human but its own three processes, so each
        can be played by itself: the same draws from the same streams, the same sums
        of delays, at a fifth of SimPy's cost per event. They meet at two points:
        every move is a stress event too (the order of a move and a stress event at
        one instant changes no number), and a meal due while asleep waits for the
        next waking; a meal due at the very instant of a move (probability zero: meal
        times are sums of exponential gaps) is taken as after the move.
        ``tests/test_world.py`` holds it to ``World.run_until``'s histories.
        """
        awake, since = self.awake, self.awake_since
        location_log, move_ticks, awake_after, wakes = [self.location_log[0]], [], [], []
        t = 0.0
        for delay, code in self.location_steps() or ():
            t = t + delay  # the calendar's own sum: now + delay
            if not t < end:
                break
            if code is None:
                continue
            now_awake = code not in ASLEEP_CODES
            if now_awake and not awake:
                since = t
                wakes.append(t)
            awake = now_awake
            location_log.append((t, code, since if awake else np.nan))
            move_ticks.append(t)
            awake_after.append(awake)
        meals, t = [0.0], 0.0
        gaps = _gaps(self.meal_rng, self.meal_mean_ticks, end)
        while True:
            t = t + next(gaps)
            if not t < end:
                break
            k = bisect_right(move_ticks, t)
            if not (awake_after[k - 1] if k else self.awake):
                w = bisect_right(wakes, t)
                if w == len(wakes):
                    break  # asleep through the end: the meal never comes
                t = wakes[w]
            meals.append(t)
        stress_ticks, t = [], 0.0
        gaps = _gaps(self.stress_rng, self.stress_mean_ticks, end)
        while True:
            t = t + next(gaps)
            if not t < end:
                break
            stress_ticks.append(t)
        stress_ticks = sorted(stress_ticks + move_ticks)
        level, at, decay, step = 0.0, 0.0, self.stress_decay, self.stress_step
        levels = [0.0]
        for t in stress_ticks:
            level = decayed_stress(level, at, t, decay) + step  # as _add_stress
            at = t
            levels.append(level)
        ticks, codes, awake_since = zip(*location_log, strict=True)
        return History.from_logs(
            self, ticks, codes, awake_since, meals, [0.0, *stress_ticks], levels
        )

    def location_steps(self) -> Iterator[tuple[float, int | None]] | None:
        """The location changes as ``(delay in ticks, new location)``, from the start
        (new location None: the process wakes and stays).

        None for a human without its own location process; a subclass that has one
        runs it on the calendar by starting ``_step_locations``.
        """
        return None

    def _step_locations(self):
        """The location process: ``location_steps`` played on the calendar."""
        for delay, code in self.location_steps():
            yield UrgentTimeout(self.env, delay)
            if code is not None:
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
        here = self.location
        while True:
            p_leave = leave[here]
            if p_leave <= 0.0:
                return  # absorbing state
            delay = float(rng.geometric(p_leave))
            c = cumulative[here]
            here = min(bisect_right(c, rng.random() * c[-1]), last)
            yield delay, here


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

    @classmethod
    def from_human(cls, human: Human) -> History:
        ticks, codes, awake_since = zip(*human.location_log, strict=True)
        stress_ticks, stress_levels = zip(*human.stress_log, strict=True)
        return cls.from_logs(
            human, ticks, codes, awake_since, human.meal_log, stress_ticks, stress_levels
        )

    @classmethod
    def from_logs(
        cls,
        human: Human,
        location_ticks: Sequence[float],
        location_codes: Sequence[int],
        awake_since: Sequence[float],
        meal_ticks: Sequence[float],
        stress_ticks: Sequence[float],
        stress_levels: Sequence[float],
    ) -> History:
        """The arrays of ``human``'s event logs, one sequence per field."""
        codes = np.array(location_codes, dtype=np.int64)
        asleep = codes == ASLEEP_CODES[0]
        for code in ASLEEP_CODES[1:]:  # np.isin costs tens of microseconds per call
            asleep |= codes == code
        return cls(
            name=human.name,
            kind=human.kind,
            location_ticks=np.array(location_ticks, dtype=float),
            location_codes=codes,
            awake_since=np.where(asleep, np.nan, np.array(awake_since, dtype=float)),
            meal_ticks=np.array(meal_ticks, dtype=float),
            stress_ticks=np.array(stress_ticks, dtype=float),
            stress_levels=np.array(stress_levels, dtype=float),
            stress_decay=human.stress_decay,
            hours_per_tick=human.hours_per_tick,
        )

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
