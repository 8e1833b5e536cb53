"""Which engine runs a scenario: the one place that chooses."""

from __future__ import annotations

from collections.abc import Iterator

from mission.config import Scenario
from mission.engine.lockstep import iter_block
from mission.engine.model import RequestModel
from mission.engine.rows import RunResult
from mission.engine.tasks import run_tasks


def run_runs(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> list[RunResult]:
    """Runs ``runs`` of ``scenario``: study mode in one lockstep block, task mode one by one."""
    return list(iter_runs(scenario, runs, model))


def iter_runs(
    scenario: Scenario, runs: list[int], model: RequestModel | None = None
) -> Iterator[RunResult]:
    """:func:`run_runs`'s results one at a time (a caller that writes and drops each
    holds one run's columns, not the block's: see ``iter_block``)."""
    model = model or RequestModel(scenario)
    if scenario.failures.mode == "periodic":
        yield from iter_block(scenario, list(runs), model)
    else:
        for r in runs:
            yield run_tasks(scenario, r, model)


def run_engine(scenario: Scenario, run: int, model: RequestModel | None = None) -> RunResult:
    """One run of ``scenario`` (the same rows as that run inside any block)."""
    return run_runs(scenario, [run], model)[0]
