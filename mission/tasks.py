"""Deprecated location of the task engine: use ``mission.engine.tasks``."""

from __future__ import annotations

from mission.engine.rows import RunResult
from mission.engine.tasks import (
    TASK_COLUMNS,
    Dispatcher,
    TaskLog,
    TaskRobot,
    help_minutes,
    plan_for,
    run_tasks,
    sample_duration,
    simulate_policy,
)

__all__ = [
    "TASK_COLUMNS",
    "Dispatcher",
    "RunResult",
    "TaskLog",
    "TaskRobot",
    "help_minutes",
    "plan_for",
    "run_tasks",
    "sample_duration",
    "simulate_policy",
]
