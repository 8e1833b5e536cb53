"""Earth-Mars light-time from the circular-orbit geometry, by hand."""

from __future__ import annotations

import math

import pytest

from mission.config import AU_LIGHT_MINUTES, LightTime
from mission.lighttime import distance_au, one_way_minutes, round_trip_hours

SYNODIC = 779.94


def test_au_light_time_constant():
    # 1 au = 149 597 870 700 m, c = 299 792 458 m/s: 499.004784 s
    assert pytest.approx(499.004784, abs=1e-6) == AU_LIGHT_MINUTES * 60


def test_opposition_and_conjunction():
    lt = LightTime()
    # opposition (phase 0): 1.524 - 1.0 = 0.524 au -> 0.524 * 8.31675 = 4.358 min
    assert distance_au(lt, 0.0) == pytest.approx(0.524)
    assert one_way_minutes(lt, 0.0) == pytest.approx(0.524 * 499.004784 / 60, rel=1e-9)
    assert 4.35 < one_way_minutes(lt, 0.0) < 4.37
    # conjunction, half a synodic period later: 2.524 au -> 20.99 min
    half = SYNODIC / 2 * 24.0
    assert distance_au(lt, half) == pytest.approx(2.524)
    assert one_way_minutes(lt, half) == pytest.approx(2.524 * 499.004784 / 60, rel=1e-9)
    assert 20.98 < one_way_minutes(lt, half) < 21.0


def test_quadrature_and_phase_field():
    # a quarter period from opposition, theta = 90 deg: d = sqrt(1 + 1.524^2) = 1.82277 au
    lt = LightTime(phase_days=SYNODIC / 4)
    assert distance_au(lt, 0.0) == pytest.approx(math.sqrt(1 + 1.524**2))
    assert one_way_minutes(lt, 0.0) == pytest.approx(1.8227935 * 8.3167464, rel=1e-6)
    # the phase field and elapsed mission time are interchangeable
    assert one_way_minutes(LightTime(phase_days=100.0), 0.0) == pytest.approx(
        one_way_minutes(LightTime(), 100.0 * 24.0)
    )
    # symmetric about opposition and periodic
    assert one_way_minutes(LightTime(phase_days=-50), 0) == pytest.approx(
        one_way_minutes(LightTime(phase_days=50), 0)
    )
    assert one_way_minutes(LightTime(phase_days=SYNODIC + 30), 0) == pytest.approx(
        one_way_minutes(LightTime(phase_days=30), 0)
    )


def test_round_trip_is_twice_one_way_and_zero_when_absent():
    lt = LightTime(phase_days=SYNODIC / 2)
    assert round_trip_hours(lt, 5.0) == pytest.approx(2 * one_way_minutes(lt, 5.0) / 60)
    assert round_trip_hours(None, 5.0) == 0.0
    assert round_trip_hours(LightTime(enabled=False), 5.0) == 0.0


def test_other_radii():
    lt = LightTime(earth_radius_au=1.0, mars_radius_au=2.0)
    assert distance_au(lt, 0.0) == pytest.approx(1.0)
    assert distance_au(lt, SYNODIC / 2 * 24) == pytest.approx(3.0)
