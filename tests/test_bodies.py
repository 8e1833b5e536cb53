"""Any body's light and day: a constant light delay beside the Earth-Mars orbits, a
mission length in hours, and the crew's day kept apart from the body's solar day
(light and season follow the body, schedules and drift steps the crew)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mission.cli import main
from mission.config import Scenario, load_scenario
from mission.lighttime import round_trip_hours
from mission.schedule import location_at

LUNAR = Path("scenarios/lunar_outpost.yaml")


def test_a_constant_one_way_delay_replaces_the_orbit_model() -> None:
    s = load_scenario(LUNAR)
    for hour in (0.0, 100.0, 335.0):
        assert round_trip_hours(s.light_time, hour) == pytest.approx(2 * 1.3 / 3600)
    orbit = load_scenario(Path("scenarios/mars_traverse.yaml")).light_time
    assert round_trip_hours(orbit, 0.0) > 0.5  # near conjunction: ~42 min round trip


def test_a_mission_in_hours_counts_hours_not_solar_days() -> None:
    s = load_scenario(LUNAR)
    assert s.clock.duration_days is None and s.clock.mission_hours == 336.0
    assert s.clock.duration_ticks == 336 * 12  # 5-minute ticks
    # before: only duration_days, so 14 lunar days would have been 14 x 708.7 hours
    resolved = Scenario.from_dict(s.resolved())  # the saved file loads again
    assert resolved.fingerprint() == s.fingerprint()


def test_both_lengths_at_once_are_refused_naming_the_fields(tmp_path, capsys) -> None:
    path = tmp_path / "both.yaml"
    path.write_text(
        "name: both\nactors: {crew: 1, ground: 1}\npolicies: [random]\n"
        "clock: {duration_days: 2, duration_hours: 48}\n"
    )
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "duration_days and duration_hours are both given" in err and "Traceback" not in err


def test_old_scenarios_keep_their_fingerprint() -> None:
    # the fields added here hold their defaults in every older scenario: folders resume
    s = load_scenario(Path("scenarios/mars_sol.yaml"))
    resolved = s.resolved()
    for block, key in (("clock", "duration_hours"), ("clock", "crew_day_hours")):
        assert resolved[block][key] is None
        del resolved[block][key]
    del resolved["analysis"]["primary"], resolved["analysis"]["min_runs_per_event"]
    assert Scenario.from_dict(resolved).fingerprint() == s.fingerprint()


def test_the_crews_day_sets_the_schedule_and_the_bodys_day_the_light() -> None:
    s = load_scenario(
        LUNAR,
        {
            "failures": {"mode": "periodic"},
            "tasks": None,
            "assistance": None,
            "light_time": None,
            "schedule": {
                "timeline": [
                    {"start_hour": 0, "location": "sleeping"},
                    {"start_hour": 8, "location": "habitat"},
                ]
            },
        },
    )
    assert s.clock.crew_day == 24.0 and s.clock.hours_per_day == 708.7
    from mission.clock import environment
    from mission.world import World

    crew = World(s, 5).human("Base-1")
    steps, now = [], 0.0
    for delay, code in crew.location_steps():
        now += delay
        if code is not None:
            steps.append(now / s.clock.ticks_per_hour)
        if len(steps) == 3:
            break
    # before: the timeline repeated every 708.7 hours; now every 24 (the crew's day)
    assert steps == pytest.approx([8.0, 24.0, 32.0])
    assert location_at(s.schedule, s.clock.crew_day, 0.0, 25.0) == location_at(
        s.schedule, s.clock.crew_day, 0.0, 1.0
    )
    # the light follows the lunar day: a day of the crew moves it little; half a lunar
    # day (354 h) turns day into night
    z = environment(s.clock, np.array([0.0, 24.0, 354.35]) * s.clock.ticks_per_hour)
    assert abs(z[1, 1] - z[0, 1]) < 0.15 and z[2, 1] == 0.0


def test_a_timeline_longer_than_the_crews_day_is_refused(tmp_path, capsys) -> None:
    path = tmp_path / "long.yaml"
    path.write_text(
        "name: long\nactors: {crew: 1, ground: 1}\npolicies: [random]\n"
        "clock: {hours_per_day: 708.7, crew_day_hours: 24}\n"
        "schedule: {timeline: [{start_hour: 0, location: sleeping},"
        " {start_hour: 30, location: habitat}]}\n"
    )
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert "start_hour must be < the crew's day, clock.crew_day_hours (24)" in err


@pytest.mark.slow
def test_the_lunar_outpost_runs_with_its_light_delay(tmp_path) -> None:
    from mission.study import run_study

    out = tmp_path / "lunar"
    # three days of the fourteen: the delay is the same at every hour
    scenario = load_scenario(LUNAR, {"runs": 2, "clock.duration_hours": 72.0})
    assert run_study(scenario, out, jobs=1).ok
    ledger = pd.read_csv(out / "ledger.csv")
    ground = ledger[ledger["actor"].str.startswith("Houston")]
    assert len(ground) and np.allclose(ground["delay_hours"], 2 * 1.3 / 3600)
    assert (ledger.loc[~ledger.index.isin(ground.index), "delay_hours"] == 0).all()
    assert ledger["hours"].max() <= 72.0
