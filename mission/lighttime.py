"""Earth-Mars signal delay over the synodic cycle (``light_time:``).

Circular, coplanar orbits (radii ``earth_radius_au``, ``mars_radius_au``): at Earth
day ``t`` the synodic angle is ``theta = 2 pi (phase_days + t) / synodic_period_days``
(0 at opposition), the distance ``d = sqrt(r_e^2 + r_m^2 - 2 r_e r_m cos theta)`` AU,
and the one-way light time ``d * AU / c``. With the defaults that is 0.524 AU =
4.36 min at opposition and 2.524 AU = 20.99 min at conjunction. Over a mission of a
few sols the delay changes little; over months it sweeps the whole range.
"""

from __future__ import annotations

import math

import numpy as np

from mission.config import AU_LIGHT_MINUTES, LightTime

EARTH_DAY_HOURS = 24.0


def distance_au(lt: LightTime, hours: float | np.ndarray) -> float | np.ndarray:
    """Earth-Mars distance at mission hour ``hours``."""
    theta = 2.0 * math.pi * (lt.phase_days + np.asarray(hours) / EARTH_DAY_HOURS)
    theta = theta / lt.synodic_period_days
    re, rm = lt.earth_radius_au, lt.mars_radius_au
    d = np.sqrt(re * re + rm * rm - 2.0 * re * rm * np.cos(theta))
    return float(d) if np.ndim(d) == 0 else d


def one_way_minutes(lt: LightTime, hours: float | np.ndarray) -> float | np.ndarray:
    """One-way signal delay at mission hour ``hours``, in minutes."""
    return distance_au(lt, hours) * AU_LIGHT_MINUTES


def round_trip_hours(lt: LightTime | None, hours: float) -> float:
    """Round-trip delay seen by a ground controller's help requested at ``hours``
    (0 when light-time is absent or disabled). The signal's flight time is taken
    at the request: the geometry changes by seconds over one round trip."""
    if lt is None or not lt.enabled:
        return 0.0
    if lt.one_way_seconds is not None:  # a body whose distance barely changes
        return 2.0 * lt.one_way_seconds / 3600.0
    return 2.0 * float(one_way_minutes(lt, hours)) / 60.0
