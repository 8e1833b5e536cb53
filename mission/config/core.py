"""The world the robots work in: time, subtask types, how failures arise, the
hidden reward model's population draw, and the context a policy sees
(model-spec sections 2, 4 and 5).
"""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from mission.config.strict import (
    FACTOR_MAX,
    HOURS_MAX,
    MAX_ROBOTS,
    MAX_TICKS,
    MINUTES_MAX,
    Name,
    NonNegativeFloat,
    Probability,
    Seed,
    Strict,
    bounded,
    bounded_int,
    described,
)

SHARED_FEATURES = ("season", "light")
#: features the hidden reward model is built on (model-spec section 5), in order
REWARD_ACTOR_FEATURES = ("time_awake", "time_in_location", "time_since_food", "stress")
#: features a policy's context may use (model-spec section 3: context specification
#: is an experiment, not a code change)
POLICY_ACTOR_FEATURES = (
    *REWARD_ACTOR_FEATURES,
    "proficiency",
    "loc_sleeping",
    "loc_habitat",
    "loc_eva",
    "loc_on_duty",
    "loc_off_duty",
    "asleep",
    "is_crew",
)


class Clock(Strict):
    """Time (model-spec section 2).

    Two days are kept apart: the body's solar day (``hours_per_day``: a Mars sol, a
    lunar day of 708.7 hours), which sets the light and the season, and the crew's day
    (``crew_day_hours``: the rhythm of their schedules and of drift steps), which on
    Mars is the sol and on the Moon 24 hours. The mission lasts ``duration_days`` solar
    days or ``duration_hours`` hours (one of the two).
    """

    # a tick: from 6 seconds to a day
    tick_minutes: bounded(0.1, 1440.0) = described("minutes per tick", default=5.0, unit="minutes")
    # a day: an hour to a year (Venus's is 2,802 hours)
    hours_per_day: bounded(1.0, HOURS_MAX) = described(
        "length of the body's solar day (a Mars sol; light and season follow it)",
        default=24.66,
        unit="hours",
    )
    days_per_year: bounded(1.0, 100_000.0) = described(
        "length of a year (Mars)", default=668.6, unit="days"
    )
    start_day: bounded(0.0, 1_000_000.0) = described(
        "day of the year at t = 0 (shifts season and light)", default=0.0, unit="days"
    )
    duration_days: bounded(0.0, 100_000.0, lo_open=True) | None = described(
        "length of the mission in solar days (exclusive with duration_hours)",
        default=7.0,
        unit="days (sols)",
    )
    duration_hours: bounded(0.0, 100_000.0 * HOURS_MAX, lo_open=True) | None = described(
        "length of the mission in hours (exclusive with duration_days; 'null': use it)",
        default=None,
        unit="hours",
    )
    crew_day_hours: bounded(1.0, HOURS_MAX) | None = described(
        "length of the crew's day: the day of schedule timelines and of drift steps "
        "('null': the solar day, hours_per_day; 24 on the Moon)",
        default=None,
        unit="hours",
    )

    @model_validator(mode="before")
    @classmethod
    def _one_duration(cls, data):
        if isinstance(data, dict) and data.get("duration_hours") is not None:
            if data.get("duration_days") is not None:
                raise ValueError(
                    "duration_days and duration_hours are both given (expected one of them: "
                    "duration_days counts solar days of hours_per_day, duration_hours hours)"
                )
            data = {**data, "duration_days": None}
        return data

    @model_validator(mode="after")
    def _ticks(self) -> Clock:
        ticks = self.mission_hours * self.ticks_per_hour
        if ticks > MAX_TICKS:
            length = (
                "duration_hours"
                if self.duration_hours is not None
                else ("duration_days x hours_per_day")
            )
            raise ValueError(
                f"{length} / tick_minutes is {ticks:.4g} ticks "
                f"(expected at most {MAX_TICKS:,} ticks per run: shorten the mission "
                "or lengthen tick_minutes)"
            )
        return self

    @property
    def mission_hours(self) -> float:
        """The mission's length in hours."""
        if self.duration_hours is not None:
            return self.duration_hours
        return self.duration_days * self.hours_per_day

    @property
    def crew_day(self) -> float:
        """The crew's day in hours (``crew_day_hours``, else the solar day)."""
        return self.crew_day_hours if self.crew_day_hours is not None else self.hours_per_day

    @property
    def ticks_per_hour(self) -> float:
        return 60.0 / self.tick_minutes

    @property
    def hours_per_tick(self) -> float:
        return self.tick_minutes / 60.0

    @property
    def duration_ticks(self) -> int:
        return int(round(self.mission_hours * self.ticks_per_hour))


class SubtaskType(Strict):
    """A subtask type. The task-mode fields are ignored in study mode."""

    name: Name = described("the type's name")
    # 0.6 seconds to a year: task mode simulates mission minutes / this many subtasks
    duration_minutes: bounded(0.01, MINUTES_MAX) = described(
        "task mode: mean duration of a subtask of this type", default=30.0, unit="minutes"
    )
    failure_probability: Probability = described(
        "task mode: probability that it fails", default=0.2, unit="probability"
    )


class Failures(Strict):
    """How failures arise (model-spec section 4)."""

    mode: Literal["periodic", "tasks"] = described(
        "'periodic' (study mode) or 'tasks' (task mode)", default="periodic"
    )
    every_ticks: bounded_int(1, MAX_TICKS) = described(
        "study mode: ticks between failures of a robot", default=1, unit="ticks"
    )
    robots: Annotated[list[Name], Field(max_length=MAX_ROBOTS)] = described(
        "the robots, in order", default_factory=lambda: ["Robot-1"]
    )

    @field_validator("robots")
    @classmethod
    def _robots(cls, v: list[str]) -> list[str]:
        if not v:
            raise ValueError("no robots (expected at least one robot name)")
        if len(set(v)) != len(v):
            raise ValueError("a robot name is listed twice (expected unique robot names)")
        return v


# Beta shape parameters and cost ranges: at most a million
IntRange = tuple[bounded_int(-1_000_000, 1_000_000), bounded_int(-1_000_000, 1_000_000)]
FloatRange = tuple[bounded(-FACTOR_MAX, FACTOR_MAX), bounded(-FACTOR_MAX, FACTOR_MAX)]


class Rewards(Strict):
    """The hidden reward model's population draw (model-spec section 5)."""

    population_seed: Seed = described("seed of the population draw", default=1, unit="integer seed")
    crew_successes: IntRange = described(
        "range of a crew member's success counts", default=(1, 10), unit="counts [low, high]"
    )
    ground_successes: IntRange = described(
        "range of a controller's success counts", default=(5, 10), unit="counts [low, high]"
    )
    failures: IntRange = described(
        "range of failure counts (both kinds)", default=(1, 10), unit="counts [low, high]"
    )
    cost: FloatRange = described(
        "range of the fixed cost of a type", default=(1.0, 10.0), unit="cost units [low, high]"
    )
    asleep_penalty: NonNegativeFloat = described(
        "cost added when the actor is sleeping or off duty", default=100.0, unit="cost units"
    )
    eva_penalty: NonNegativeFloat = described(
        "cost added when the actor is on EVA", default=10.0, unit="cost units"
    )
    noise_sd: NonNegativeFloat = described(
        "standard deviation of the observation noise", default=0.0, unit="reward units"
    )

    @field_validator("crew_successes", "ground_successes", "failures", "cost")
    @classmethod
    def _range(cls, v: tuple) -> tuple:
        lo, hi = v
        if lo <= 0 or hi < lo:
            raise ValueError(f"got [{lo}, {hi}] (expected [low, high] with 0 < low <= high)")
        return v


class Context(Strict):
    """What the policy sees (the reward model always uses the spec's features)."""

    shared: list[Literal["season", "light"]] = described(
        "shared features the policy sees ('season' = e_s, 'light' = e_l)",
        default_factory=lambda: list(SHARED_FEATURES),
    )
    actor: list[str] = described(
        "actor features the policy sees", default_factory=lambda: list(REWARD_ACTOR_FEATURES)
    )

    @field_validator("actor")
    @classmethod
    def _known(cls, v: list[str]) -> list[str]:
        unknown = [f for f in v if f not in POLICY_ACTOR_FEATURES]
        if unknown:
            raise ValueError(
                f"unknown feature(s) {', '.join(map(repr, unknown))} "
                f"(expected any of {', '.join(POLICY_ACTOR_FEATURES)})"
            )
        if len(set(v)) != len(v):
            raise ValueError("a feature is listed twice (expected each feature once)")
        return v
