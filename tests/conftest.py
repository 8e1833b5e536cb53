"""Shared helpers for the tests: small scenarios that run in milliseconds."""

from __future__ import annotations

import copy
from typing import Any

import pytest

from mission.config import Scenario

BASELINE_POLICIES = [{"name": "random"}, {"name": "uninformed_static"}, {"name": "informed_static"}]


def small_scenario(**overrides: Any) -> Scenario:
    """The study's baseline shape over a short mission (a third of a sol by default)."""
    data: dict[str, Any] = {
        "name": "small",
        "actors": {"crew": 2, "ground": 2},
        "clock": {"duration_days": 0.3},
        "policies": copy.deepcopy(BASELINE_POLICIES),
        "runs": 3,
        "seed": 7,
    }
    for key, value in overrides.items():
        data[key] = value
    return Scenario.from_dict(data)


@pytest.fixture
def small() -> Scenario:
    return small_scenario()
