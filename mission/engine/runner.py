"""Which engine runs a scenario: the one place that chooses."""

from __future__ import annotations

from mission.config import Scenario
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
from mission.engine.rows import RunResult
from mission.engine.tasks import run_tasks


def run_runs(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> list[RunResult]:
    """Runs ``runs`` of ``scenario``: study mode in one lockstep block, task mode one by one."""
    model = model or RequestModel(scenario)
    if scenario.failures.mode == "periodic":
        return run_block(scenario, list(runs), model)
    return [run_tasks(scenario, r, model) for r in runs]


def run_engine(scenario: Scenario, run: int, model: RequestModel | None = None) -> RunResult:
    """One run of ``scenario`` (the same rows as that run inside any block)."""
    return run_runs(scenario, [run], model)[0]
