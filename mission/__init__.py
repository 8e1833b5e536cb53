"""mission-sim: whom should a failed space robot ask for help?

Notebook API::

    import mission
    scenario = mission.load_scenario("scenarios/mars_sol.yaml")
    results = mission.run(scenario, runs=5)      # in memory
    results.ledger                                # tidy pandas DataFrame
    mission.run_study(scenario, "results/x")      # streamed to disk, like the CLI
"""

from __future__ import annotations

from dataclasses import dataclass

import pandas as pd

from mission.scenario import Scenario, ScenarioError, expand_sweep, load_scenario
from mission.study import run_study

__all__ = [
    "Results",
    "Scenario",
    "ScenarioError",
    "expand_sweep",
    "load_scenario",
    "run",
    "run_study",
]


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
    from mission import ledger
    from mission.run import Model, run_engine

    if scenario.sweep is not None:
        raise ValueError("mission.run takes a single scenario; expand_sweep() gives its cells")
    model = Model(scenario)
    frames = [
        ledger.frame(run_engine(scenario, r, model).columns) for r in range(runs or scenario.runs)
    ]
    return Results(scenario, pd.concat(frames, ignore_index=True))
