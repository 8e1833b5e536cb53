"""mission-sim: whom should a failed space robot ask for help?

Notebook API::

    import mission
    scenario = mission.load_scenario("scenarios/mars_sol.yaml")
    results = mission.run(scenario, runs=5)      # in memory
    results.ledger                                # tidy pandas DataFrame
    mission.run_study(scenario, "results/x")      # streamed to disk, like the CLI

Names are imported on first use, so that ``mission-sim`` starts (and answers
Ctrl-C) before pandas and the simulator are loaded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

    from mission.config import Scenario

__all__ = [
    "Results",
    "Scenario",
    "ScenarioError",
    "expand_sweep",
    "load_scenario",
    "run",
    "run_study",
]

_LAZY = {
    "Scenario": "mission.config",
    "ScenarioError": "mission.config",
    "expand_sweep": "mission.config",
    "load_scenario": "mission.config",
    "run_study": "mission.study",
}


def __dir__() -> list[str]:
    # the lazy names are not in the module dict until first use; tab completion
    # should offer the public API anyway
    return list(__all__)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'mission' has no attribute {name!r}")


@dataclass(frozen=True)
class Results:
    """In-memory results of ``mission.run``: the ledger as a DataFrame."""

    scenario: Scenario
    ledger: pd.DataFrame


def run(scenario: Scenario, runs: int | None = None) -> Results:
    """Run a (non-sweep) scenario in this process and return its ledger.

    Meant for small experiments in a notebook; use ``run_study`` (or the CLI) for
    large studies, which streams runs to disk in parallel.
    """
    import pandas as pd

    from mission.engine.choose import run_runs
    from mission.run_frames import frame

    if scenario.sweep is not None:
        raise ValueError("mission.run takes a single scenario; expand_sweep() gives its cells")
    results = run_runs(scenario, list(range(runs or scenario.runs)))
    frames = [frame(r.columns) for r in results]
    return Results(scenario, pd.concat(frames, ignore_index=True))
