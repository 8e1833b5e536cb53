"""Scenario blocks beyond the study: task queues, timed assistance, light-time,
drifting humans and crew schedules.

Each block is an optional field of ``Scenario`` that defaults to ``None`` (absent),
so a scenario without them is the study's model, and its ledger is unchanged byte
for byte. Cross-references (robot, actor and subtask names, sol lengths) are checked
by ``check_options`` once the whole scenario is known.
"""

from __future__ import annotations

import difflib
from typing import TYPE_CHECKING, Literal

from pydantic import field_validator, model_validator

from mission.config.strict import (
    AU_MAX,
    DAYS_MAX,
    HOURS_MAX,
    MINUTES_MAX,
    FieldIssues,
    Name,
    NamedSpec,
    NonNegativeFloat,
    Strict,
    bounded,
    check_name,
    described,
)

if TYPE_CHECKING:
    from mission.config.scenario import Scenario

Minutes = bounded(0.0, MINUTES_MAX)
PositiveMinutes = bounded(0.0, MINUTES_MAX, lo_open=True)
Hours = bounded(0.0, HOURS_MAX)
SignedHours = bounded(-HOURS_MAX, HOURS_MAX)
#: at least 36 seconds: steps per run stay bounded by the mission's length
StepHours = bounded(0.01, HOURS_MAX)
Days = bounded(0.0, DAYS_MAX)
PositiveDays = bounded(0.0, DAYS_MAX, lo_open=True)
SignedDays = bounded(-DAYS_MAX, DAYS_MAX)
Radius = bounded(0.0, AU_MAX, lo_open=True)
CoefficientOfVariation = bounded(0.0, 100.0, lo_open=True)
#: weights live in [0, 1]: a larger step per sol is clipped to the bounds at once
DriftSd = bounded(0.0, 10.0)

#: one astronomical unit divided by the speed of light, in minutes (IAU 2012 au)
AU_LIGHT_MINUTES = 149_597_870_700.0 / 299_792_458.0 / 60.0


# --------------------------------------------------------------------------------------
# 1. task mode


class TaskSpec(Strict):
    """A task: subtask types done in this order (the study's Fig. 3)."""

    name: Name = described("task name")
    subtasks: list[Name] = described("subtask types, in order", min_length=1)


class GoalSpec(Strict):
    """A goal: tasks done in this order."""

    name: Name = described("goal name")
    tasks: list[TaskSpec] = described("the goal's tasks, in order", min_length=1)


class Plan(Strict):
    """One robot's work: ``goals`` (goals -> tasks -> subtasks), or the shorthand
    ``queue`` (one goal with one task of these subtask types). With ``repeat`` the
    robot starts over when done, until the mission ends."""

    goals: list[GoalSpec] | None = described(
        "the plan as goals -> tasks -> subtask types", default=None
    )
    queue: list[Name] | None = described(
        "shorthand: subtask types, in order (give 'goals' or 'queue')", default=None
    )
    repeat: bool = described("start over when the plan is done", default=True)

    @model_validator(mode="after")
    def _one_form(self) -> Plan:
        if (self.goals is None) == (self.queue is None):
            raise ValueError("give either goals or queue (expected exactly one of them)")
        if self.queue is not None and not self.queue:
            raise ValueError("queue is empty (expected at least one subtask type)")
        return self

    def steps(self) -> list[tuple[str, str, str]]:
        """The plan flattened to ``(goal, task, subtask type)`` in work order."""
        if self.queue is not None:
            return [("queue", "queue", s) for s in self.queue]
        return [(g.name, t.name, s) for g in self.goals or [] for t in g.tasks for s in t.subtasks]


class Tasks(Strict):
    """Task mode (``failures.mode: tasks``, model-spec section 4).

    Each robot of ``failures.robots`` follows ``plans[robot]``, or ``default`` if it
    has none. A subtask lasts a random time with mean ``SubtaskType.duration_minutes``
    (``fixed``, ``exponential``, or ``lognormal`` with coefficient of variation
    ``duration_cv``), then fails with ``SubtaskType.failure_probability``.
    """

    plans: dict[Name, Plan] = described("a plan per robot name", default_factory=dict)
    default: Plan | None = described(
        "the plan of every robot without one (same fields as a plan)", default=None
    )
    duration_distribution: Literal["fixed", "exponential", "lognormal"] = described(
        "'fixed', 'exponential' or 'lognormal'", default="lognormal"
    )
    duration_cv: CoefficientOfVariation = described(
        "coefficient of variation of a lognormal duration", default=0.5, unit="ratio"
    )


# --------------------------------------------------------------------------------------
# 2. assistance takes time


class HelpTime(Strict):
    """How long one assistance takes (the actor is busy for it)."""

    distribution: Literal["fixed", "exponential", "lognormal"] = described(
        "'fixed', 'exponential' or 'lognormal'", default="exponential"
    )
    mean_minutes: Minutes = described("mean help duration", default=15.0, unit="minutes")
    sd_minutes: PositiveMinutes | None = described(
        "lognormal only: standard deviation ('null': half the mean)", default=None, unit="minutes"
    )


class KindHelpTimes(Strict):
    crew: HelpTime = described("help time of a crew member", default_factory=HelpTime)
    ground: HelpTime = described("help time of a ground controller", default_factory=HelpTime)


class Assistance(Strict):
    """Help takes time; each actor helps one robot at a time (task mode).

    ``duration`` applies to every subtask type except those in ``by_subtask``.
    ``idle_cost_per_hour`` > 0 adds the robot's expected idle time to the cost of
    each actor: ``cost += idle_cost_per_hour * (hours already waited + mean help
    hours of that actor for that type + that actor's round-trip light-time)``.
    The default 0 keeps the spec's reward.
    """

    duration: KindHelpTimes = described(
        "help times by actor kind (crew, ground), for every subtask type",
        default_factory=KindHelpTimes,
    )
    by_subtask: dict[Name, KindHelpTimes] = described(
        "per subtask type, 'crew' and 'ground' help times replacing 'duration' "
        "(a kind left out takes the defaults above, not 'duration''s)",
        default_factory=dict,
    )
    idle_cost_per_hour: NonNegativeFloat = described(
        "cost per hour of the robot's expected idle time", default=0.0, unit="reward units per hour"
    )
    feedback: Literal["on_completion", "immediate"] = described(
        "when the policy learns a request's reward: 'on_completion', when the help and its "
        "light round trip end (requests decided meanwhile are decided without it), or "
        "'immediate', at the decision, as the study assumed",
        default="on_completion",
    )

    def help_time(self, subtask: str, kind: str) -> HelpTime:
        return getattr(self.by_subtask.get(subtask, self.duration), kind)


# --------------------------------------------------------------------------------------
# 3. Earth light-time


class LightTime(Strict):
    """Round-trip signal delay to ground controllers.

    ``one_way_seconds``: a constant delay (the Moon: about 1.3 s), and the orbit fields
    are not used. Otherwise Earth-Mars on circular coplanar orbits: the synodic angle is
    ``theta(t) = 2 pi (phase_days + t / 24 h) / synodic_period_days`` (Earth days;
    ``phase_days = 0`` is opposition, ``synodic_period_days / 2`` conjunction), the
    distance ``d = sqrt(r_e^2 + r_m^2 - 2 r_e r_m cos theta)`` in AU, and the one-way
    delay ``d * AU / c`` (about 4.4 min at opposition, 21 min at conjunction).
    """

    enabled: bool = described("whether the delay applies", default=True)
    synodic_period_days: PositiveDays = described(
        "Earth days between oppositions", default=779.94, unit="Earth days"
    )
    phase_days: SignedDays = described(
        "days since opposition at t = 0", default=0.0, unit="Earth days"
    )
    earth_radius_au: Radius = described("Earth's orbit radius 'r_e'", default=1.0, unit="AU")
    mars_radius_au: Radius = described("Mars's orbit radius 'r_m'", default=1.524, unit="AU")
    # up to a light-day: beyond any body a crew would be sent to
    one_way_seconds: bounded(0.0, 86_400.0) | None = described(
        "a constant one-way delay instead of the Earth-Mars orbits (the Moon: 1.3); "
        "'null': the orbit model",
        default=None,
        unit="seconds",
    )


# --------------------------------------------------------------------------------------
# 4. drifting humans


class DriftStep(Strict):
    """A step change in one actor's reward weights at the start of sol ``sol``:
    multiplied by ``scale`` (an injury: < 1), or redrawn from the actor's Beta
    (a new crew member)."""

    sol: Days = described("the sol at whose start the change happens", unit="sols")
    actor: Name = described("the actor it changes")
    change: Literal["scale", "redraw"] = described("'scale' or 'redraw'", default="scale")
    scale: NonNegativeFloat = described("factor of a 'scale' change", default=0.5, unit="factor")


class Drift(Strict):
    """Drift of the hidden reward weights ``w_vj`` (policies are not told).

    Every weight follows a random walk with standard deviation ``sd_per_sol`` per
    sol, stepped every ``step_hours`` and clipped to [0, 1] after each step; ``steps``
    add step changes. Weights are read at the hour grid point at or before the event.
    """

    sd_per_sol: DriftSd = described(
        "standard deviation of the random walk per sol", default=0.0, unit="weight units per sol"
    )
    step_hours: StepHours = described("hours between steps of the walk", default=1.0, unit="hours")
    steps: list[DriftStep] = described("step changes", default_factory=list)


# --------------------------------------------------------------------------------------
# 5. crew schedules


class ScheduleEntry(Strict):
    start_hour: Hours = described(
        "hour from the start of the crew's day (below 'clock.crew_day_hours', by default "
        "'clock.hours_per_day')",
        unit="hours",
    )
    location: Literal["sleeping", "habitat", "eva"] = described("'sleeping', 'habitat' or 'eva'")


class Schedule(Strict):
    """Crew location from a daily timeline instead of the Markov chain.

    ``timeline`` gives, for one sol, the hour (from sol start) at which each location
    begins; before the first entry the last one still holds (the timeline wraps).
    It applies to the crew named in ``crew`` (default: every crew member), each
    shifted by ``offset_hours[name]`` (their sol starts that much later).
    """

    timeline: list[ScheduleEntry] = described(
        "entries with strictly increasing 'start_hour'", min_length=1
    )
    crew: list[Name] | None = described("the crew who follow it ('null': all)", default=None)
    offset_hours: dict[Name, SignedHours] = described(
        "per crew member, how much later their sol starts", default_factory=dict, unit="hours"
    )

    @field_validator("timeline")
    @classmethod
    def _sorted(cls, v: list[ScheduleEntry]) -> list[ScheduleEntry]:
        hours = [e.start_hour for e in v]
        if hours != sorted(hours) or len(set(hours)) != len(hours):
            raise ValueError(
                "start_hour values must increase strictly (expected a sorted timeline)"
            )
        return v


# --------------------------------------------------------------------------------------
# cross-references


def check_options(s: Scenario) -> None:
    """Raise ``ValueError`` naming every dangling reference of the optional blocks."""
    problems: list[str] = []
    robots, actors = set(s.failures.robots), {a.name: a.kind for a in s.actors}
    types = set(s.subtask_names)
    if s.failures.mode == "tasks":
        if s.tasks is None:
            problems.append("failures.mode is 'tasks' but there is no tasks block")
    elif any(x is not None for x in (s.tasks, s.assistance, s.light_time)):
        problems.append(
            "tasks, assistance and light_time need failures.mode: tasks (got 'periodic')"
        )
    if s.tasks is not None:
        for robot in s.tasks.plans:
            if robot not in robots:
                problems.append(f"tasks.plans.{robot}: not a robot of failures.robots")
        if s.tasks.default is None:
            for robot in s.failures.robots:
                if robot not in s.tasks.plans:
                    problems.append(f"tasks: robot {robot!r} has no plan (and no default)")
        plans = [
            *s.tasks.plans.items(),
            *([("default", s.tasks.default)] if s.tasks.default else []),
        ]
        for name, plan in plans:
            for _, _, sub in plan.steps():
                if sub not in types:
                    problems.append(f"tasks plan {name}: unknown subtask type {sub!r}")
    if s.assistance is not None:
        for sub in s.assistance.by_subtask:
            if sub not in types:
                problems.append(f"assistance.by_subtask.{sub}: unknown subtask type")
    if s.drift is not None:
        for step in s.drift.steps:
            if step.actor not in actors:
                problems.append(f"drift.steps: unknown actor {step.actor!r}")
    if s.schedule is not None:
        for name in [*(s.schedule.crew or []), *s.schedule.offset_hours]:
            if actors.get(name) != "crew":
                problems.append(f"schedule: {name!r} is not a crew member")
        if s.schedule.timeline[-1].start_hour >= s.clock.crew_day:
            which = "crew_day_hours" if s.clock.crew_day_hours is not None else "hours_per_day"
            problems.append(
                f"schedule.timeline: start_hour must be < the crew's day, clock.{which} "
                f"({s.clock.crew_day:g})"
            )
    if problems:
        raise ValueError("; ".join(dict.fromkeys(problems)))


# --------------------------------------------------------------------------------------
# 6. world processes of the user's own (mission.processes)


class ProcessSpec(NamedSpec):
    """A world process by registered name, an optional label, and its parameters."""

    name: str = described("a registered world process (mission.processes.world_process)")
    label: Name | None = described(
        "the name its random stream is keyed by (default: the name); required "
        "to list a process twice",
        default=None,
    )

    @model_validator(mode="after")
    def _known(self) -> ProcessSpec:
        from mission import processes

        try:
            processes.get(self.name)
        except processes.UnknownProcessError:
            known = processes.names()
            near = difflib.get_close_matches(self.name, known, n=1)
            hint = f"did you mean {near[0]!r}? " if near else ""
            raise FieldIssues(
                [
                    (
                        ("name",),
                        f"unknown world process {self.name!r} ({hint}registered: "
                        f"{', '.join(known) or 'none'}; a process of your own is a "
                        "@world_process function in a file given to mission-sim --import "
                        "FILE, see examples/world_process)",
                    )
                ]
            ) from None
        issues = processes.parameter_problems(self.name, self.params)
        if self.label is None:
            try:
                check_name(self.name)
            except ValueError as exc:
                issues.append((("name",), f"{exc} (give this process a 'label')"))
        if issues:
            raise FieldIssues(issues)
        return self
