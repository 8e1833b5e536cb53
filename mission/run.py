"""Deprecated location of the engine's entry points: use ``mission.engine``.

Re-exports what other modules imported from here before the engine moved into
``mission.engine``; to be deleted once their imports are rewritten.
"""

from __future__ import annotations

from mission.engine.kernel import OnlineDecisions as Assignment
from mission.engine.model import EventArrays, build_tape, make_selector
from mission.engine.model import RequestModel as Model
from mission.engine.rows import RunResult, assemble
from mission.engine.runner import run_engine
from mission.scenario import Scenario
from policies.base import PolicyError

__all__ = [
    "Assignment",
    "EventArrays",
    "Model",
    "PolicyError",
    "RunResult",
    "assemble",
    "build_tape",
    "make_selector",
    "run_engine",
    "run_study_mode",
]


def run_study_mode(scenario: Scenario, run: int, model: Model | None = None) -> RunResult:
    """One study-mode run (a lockstep block of one)."""
    return run_engine(scenario, run, model)
