"""Crew schedules: location from a daily timeline instead of the Markov chain."""

from __future__ import annotations

import hashlib

import numpy as np
from conftest import small_scenario

from ledger.csvtext import LedgerFormatter
from mission.actors import EVA, HABITAT, SLEEPING
from mission.engine.choose import run_engine
from mission.schedule import ScheduledCrew, location_at
from mission.world import World, simulate_world

TIMELINE = [
    {"start_hour": 0.0, "location": "sleeping"},
    {"start_hour": 8.0, "location": "habitat"},
    {"start_hour": 10.0, "location": "eva"},
    {"start_hour": 14.0, "location": "habitat"},
]


def _scheduled(**schedule):
    return small_scenario(
        clock={"duration_days": 2.0, "tick_minutes": 5.0, "hours_per_day": 24.0},
        schedule={"timeline": TIMELINE, **schedule},
    )


def test_location_follows_the_timeline_by_hand():
    scenario = _scheduled(crew=["Crew-1", "Crew-2"], offset_hours={"Crew-2": 3.0})
    s = scenario.schedule
    # Crew-1 (no offset): 07:59 asleep, 08:00 habitat, 12:00 eva, 23:00 habitat, 24:00 asleep
    for hour, code in [
        (7.99, SLEEPING),
        (8.0, HABITAT),
        (12.0, EVA),
        (23.0, HABITAT),
        (24.0, SLEEPING),
    ]:
        assert location_at(s, 24.0, 0.0, hour) == code
    # Crew-2 starts its sol 3 h later: at mission hour 2 it is 23:00 of its previous sol
    assert location_at(s, 24.0, 3.0, 2.0) == HABITAT
    assert location_at(s, 24.0, 3.0, 3.0) == SLEEPING
    assert location_at(s, 24.0, 3.0, 11.0) == HABITAT


def test_history_changes_exactly_at_the_timeline_boundaries():
    scenario = _scheduled(offset_hours={"Crew-2": 3.0})
    world = World(scenario, 11)
    assert all(isinstance(h, ScheduledCrew) for h in world.humans[:2])
    hist = simulate_world(scenario, 11).histories()
    tph = scenario.clock.ticks_per_hour
    one = hist[0]
    # Crew-1 changes at 8, 10, 14, then 24 + (0, 8, 10, 14), and 48 (the last tick)
    np.testing.assert_allclose(one.location_ticks / tph, [0, 8, 10, 14, 24, 32, 34, 38, 48])
    assert one.location_codes.tolist() == [0, 1, 2, 1, 0, 1, 2, 1, 0]
    two = hist[1]
    # Crew-2 at hour 0 is at 21:00 of its sol (habitat); sleeps at 3, habitat 11, eva 13, ...
    np.testing.assert_allclose(two.location_ticks[:5] / tph, [0, 3, 11, 13, 17])
    assert two.location_codes[:5].tolist() == [1, 0, 1, 2, 1]


def test_time_awake_resets_on_waking():
    scenario = _scheduled()
    hist = simulate_world(scenario, 3).histories()[0]
    tph = scenario.clock.ticks_per_hour
    codes, state = hist.states_at(np.array([9.0 * tph, 20.0 * tph]))
    np.testing.assert_allclose(state[:, 0], [1.0, 12.0])  # awake since 08:00
    np.testing.assert_allclose(state[:, 1], [1.0, 6.0])  # in the habitat since 14:00 at 20:00


def test_only_listed_crew_follow_the_schedule():
    scenario = _scheduled(crew=["Crew-2"])
    world = World(scenario, 11)
    assert not isinstance(world.humans[0], ScheduledCrew)
    assert isinstance(world.humans[1], ScheduledCrew)


def test_schedule_changes_the_ledger_and_null_schedule_does_not():
    plain = small_scenario()
    explicit = small_scenario(schedule=None)
    a = LedgerFormatter().rows(run_engine(plain, 0).columns)
    assert a == LedgerFormatter().rows(run_engine(explicit, 0).columns)
    b = LedgerFormatter().rows(
        run_engine(small_scenario(schedule={"timeline": TIMELINE}), 0).columns
    )
    assert hashlib.sha256(a.encode()).digest() != hashlib.sha256(b.encode()).digest()
