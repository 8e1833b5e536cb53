"""The humans' processes: Markov locations, duty shifts, meals, stress (model-spec 3)."""

from __future__ import annotations

import numpy as np
import pytest
import simpy
from conftest import small_scenario

from mission.actors import (
    HABITAT,
    OFF_DUTY,
    ON_DUTY,
    SLEEPING,
    CrewMember,
    GroundController,
    read_histories,
)
from mission.world import simulate_world, transition_matrix

DEFAULT = transition_matrix(small_scenario().crew.transitions)
QUIET = {"stress_mean_hours": 1e12, "meal_mean_hours": 1e12}  # no meals or stress events


def _crew(scenario, P, start=HABITAT, seed=0):
    env = simpy.Environment()
    rngs = [np.random.default_rng([seed, i]) for i in range(3)]
    crew = CrewMember(env, "c", scenario, P, start, *rngs)
    return env, crew


def _stationary(P: np.ndarray) -> np.ndarray:
    values, vectors = np.linalg.eig(P.T)
    pi = np.real(vectors[:, np.argmin(np.abs(values - 1))])
    return pi / pi.sum()


def _step_every_tick(P: np.ndarray, ticks: int, rng: np.random.Generator) -> np.ndarray:
    """The chain as the study defines it: one transition draw per tick."""
    states = np.empty(ticks, dtype=np.int64)
    cumulative = np.cumsum(P, axis=1)
    u = rng.random(ticks)
    s = HABITAT
    for t in range(ticks):
        s = min(int(np.searchsorted(cumulative[s], u[t], side="right")), 2)
        states[t] = s
    return states


@pytest.mark.slow
def test_holding_time_sampling_is_the_per_tick_chain():
    """Occupancy and mean sojourn per state match the chain's theory and a per-tick run.

    Over 1,500,000 ticks there are about 26,000 sojourns (6,500 on EVA, the rarest),
    so the standard error of a mean sojourn is about 1.2%. Occupancies are
    autocorrelated over ~100 ticks; their relative standard error is at most ~2.8%
    (EVA). Relative tolerances of 8% therefore fail only for a real difference.
    """
    ticks = 1_500_000
    scenario = small_scenario()
    env, crew = _crew(scenario, DEFAULT, seed=11)
    env.run(until=ticks + 0.5)
    hist = crew.history()
    states = hist.states_at(np.arange(1, ticks + 1, dtype=float))[0]
    reference = _step_every_tick(DEFAULT, ticks, np.random.default_rng(12))
    pi = _stationary(DEFAULT)
    expected_sojourn = 1.0 / (1.0 - np.diag(DEFAULT))
    for series in (states, reference):
        occupancy = np.bincount(series, minlength=3) / len(series)
        np.testing.assert_allclose(occupancy, pi, rtol=0.08)
        change = np.flatnonzero(np.diff(series)) + 1
        bounds = np.r_[0, change, len(series)]
        lengths = np.diff(bounds)[1:-1]  # drop the censored first and last sojourn
        kinds = series[bounds[1:-2]]
        for s in range(3):
            assert abs(lengths[kinds == s].mean() / expected_sojourn[s] - 1) < 0.08
    # holding-time sampling never produces a zero-probability move (sleeping <-> eva)
    moves = list(zip(hist.location_codes[:-1], hist.location_codes[1:], strict=True))
    assert (0, 2) not in moves and (2, 0) not in moves


def test_location_changes_happen_on_whole_ticks_and_absorbing_states_stay():
    scenario = small_scenario(humans=QUIET)
    P = DEFAULT.copy()
    env, crew = _crew(scenario, P, seed=3)
    env.run(until=5000)
    assert np.all(crew.history().location_ticks == np.round(crew.history().location_ticks))
    absorbing = np.eye(3)
    env, crew = _crew(scenario, absorbing, seed=3)
    env.run(until=5000)
    assert len(crew.location_log) == 1 and crew.location == HABITAT


def test_controller_duty_cycle_with_phase():
    # on 8 h, off 12 h, 2 h into the cycle at t = 0: on duty until 6 h, off until 18 h...
    scenario = small_scenario(humans=QUIET)
    env = simpy.Environment()
    rngs = [np.random.default_rng(i) for i in range(2)]
    ctl = GroundController(env, "g", scenario, 2.0, *rngs)
    env.run(until=12 * 100)  # 100 h
    hours = np.arange(0.25, 100, 0.5)
    codes, state = ctl.history().states_at(hours * 12)
    on = ((hours + 2.0) % 20.0) < 8.0
    np.testing.assert_array_equal(codes == ON_DUTY, on)
    np.testing.assert_array_equal(codes == OFF_DUTY, ~on)
    # time awake: hours since the shift began (since t=0 for the first shift), 0 off duty
    shift_start = hours - ((hours + 2.0) % 20.0)
    expected_awake = np.where(on, hours - np.maximum(shift_start, 0.0), 0.0)
    np.testing.assert_allclose(state[:, 0], expected_awake, atol=1e-9)
    # time in location resets at every change: at 6.25 h it is 0.25 h
    i = int(np.flatnonzero(hours == 6.25)[0])
    assert abs(state[i, 1] - 0.25) < 1e-9


def test_stress_steps_at_changes_decays_per_tick_and_floors_at_zero():
    # no stress events; a controller changes duty at 8 h (tick 96): stress 1 then
    # falls 0.1 per tick: 0.5 after 5 ticks, 0 (not negative) after 20 ticks
    scenario = small_scenario(humans=QUIET)
    env = simpy.Environment()
    ctl = GroundController(env, "g", scenario, 0.0, *[np.random.default_rng(i) for i in range(2)])
    env.run(until=200)
    _, state = ctl.history().states_at(np.array([95.0, 96.0, 101.0, 106.0, 116.0, 150.0]))
    np.testing.assert_allclose(state[:, 3], [0.0, 1.0, 0.5, 0.0, 0.0, 0.0], atol=1e-12)


def test_meals_are_never_taken_asleep_and_a_due_meal_waits_for_waking():
    scenario = small_scenario(humans={"meal_mean_hours": 3.0})
    # long sleeps (mean 500 ticks) so meals fall due while asleep
    P = np.array([[0.998, 0.002, 0.0], [0.01, 0.99, 0.0], [0.0, 1.0, 0.0]])
    env, crew = _crew(scenario, P, start=SLEEPING, seed=5)
    env.run(until=50_000)
    hist = crew.history()
    meals = hist.meal_ticks[1:]
    codes_at_meal = hist.states_at(meals)[0]
    assert (codes_at_meal != SLEEPING).all()
    wake_ticks = hist.location_ticks[1:][hist.location_codes[1:] == HABITAT]
    deferred = np.isin(meals, wake_ticks)
    assert deferred.sum() >= 10  # seen: dozens of meals taken exactly on waking
    # time since food keeps growing while asleep
    starts, ends = hist.location_ticks[:-1], hist.location_ticks[1:]
    long_sleep = (hist.location_codes[:-1] == SLEEPING) & (ends - starts > 200)
    t = starts[long_sleep][0] + 100.0
    food = hist.states_at(np.array([t, t + 50.0]))[1][:, 2]
    assert abs(food[1] - food[0] - 50.0 / 12.0) < 1e-9


def test_scalar_and_vector_reads_agree_bit_for_bit():
    scenario = small_scenario()
    env, crew = _crew(scenario, DEFAULT, seed=9)
    ticks = np.arange(1.0, 3000.0, 7.0)
    seen = []
    for t in ticks:
        env.run(until=t + 1e-9)
        s = crew.state_at(t)
        seen.append([s.location, s.time_awake, s.time_in_location, s.time_since_food, s.stress])
    codes, state = crew.history().states_at(ticks)
    seen = np.array(seen)
    np.testing.assert_array_equal(seen[:, 0], codes)
    np.testing.assert_array_equal(seen[:, 1:], state)


def test_histories_read_together_are_each_history_read_alone():
    scenario = small_scenario(actors={"crew": 3, "ground": 2}, clock={"duration_days": 1.0})
    histories = simulate_world(scenario, 4).histories()
    rng = np.random.default_rng(0)
    # whole ticks (where crew moves land: ties with 'right'), repeats, fractions, tick 0
    ticks = np.sort(np.r_[0.0, np.arange(1.0, 290.0), rng.uniform(0, 296, 200), [50.0] * 3])
    codes, state = read_histories(histories, ticks)
    assert codes.shape == (len(ticks), 5) and state.shape == (len(ticks), 5, 4)
    for a, hist in enumerate(histories):
        alone_codes, alone_state = hist.states_at(ticks)
        np.testing.assert_array_equal(codes[:, a], alone_codes)
        np.testing.assert_array_equal(state[:, a], alone_state)
    with pytest.raises(ValueError, match="ascending"):
        read_histories(histories, ticks[::-1])
