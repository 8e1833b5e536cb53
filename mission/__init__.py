"""mission-sim: whom should a failed space robot ask for help?

Notebook API::

    import mission
    scenario = mission.load_scenario("scenarios/mars_sol.yaml")
    results = mission.run(scenario, runs=5)      # in memory
    results.ledger                                # tidy pandas DataFrame
    done = mission.run(scenario, runs=5, out="results/x")  # the folder mission-sim writes
    done.summary, done.paired, done.report_path   # its tables and report.html
    mission.run_study(scenario, "results/x")      # the same (a sweep too)

Names are imported on first use, so that ``mission-sim`` starts (and answers
Ctrl-C) before pandas and the simulator are loaded.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

    from mission.config import Scenario

__all__ = [
    "Results",
    "Scenario",
    "ScenarioError",
    "StudyFailed",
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
    "run_study": "mission.folders",
    "StudyFailed": "mission.folders",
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
    """What ``mission.run`` and ``mission.run_study`` give back.

    In memory (``mission.run`` without ``out``): ``ledger``, the ledger as a DataFrame.
    Written to a folder (``out``): the ``folder`` as ``mission-sim`` writes it, its
    ``summary`` (summary.csv) and ``paired`` (paired.csv; None for a sweep, whose cells
    have their own) tables as DataFrames and ``report_path`` (report.html); the ledger
    stays on disk (``read_ledger``). ``ok``: every run succeeded.
    """

    scenario: Scenario
    ledger: pd.DataFrame | None = None
    folder: Path | None = None
    summary: pd.DataFrame | None = None
    paired: pd.DataFrame | None = None
    report_path: Path | None = None
    ok: bool = True

    @classmethod
    def from_folder(cls, scenario: Scenario, folder: Path, ok: bool = True) -> Results:
        """The results a finished study wrote into ``folder``."""
        import pandas as pd

        from ledger.contract import PAIRED_FILE, REPORT_FILE, SUMMARY_FILE

        def table(name: str) -> pd.DataFrame | None:
            path = folder / name
            return pd.read_csv(path) if path.is_file() else None

        report = folder / REPORT_FILE
        return cls(
            scenario,
            folder=folder,
            summary=table(SUMMARY_FILE),
            paired=table(PAIRED_FILE),
            report_path=report if report.is_file() else None,
            ok=ok,
        )

    def read_ledger(self, columns: list[str] | None = None) -> pd.DataFrame:
        """The ledger: in memory, or read from ``folder`` (``columns``: only those)."""
        if self.ledger is not None:
            return self.ledger if columns is None else self.ledger[columns]
        if self.folder is None:
            raise ValueError("these results have neither a ledger nor a folder")
        from ledger.read import load

        return load(self.folder, columns)


def run(
    scenario: Scenario, runs: int | None = None, out: str | Path | None = None, **options: Any
) -> Results:
    """Run a scenario and return its results.

    Without ``out``: a (non-sweep) scenario in this process, its ledger in memory, for
    small experiments in a notebook. With ``out``: ``run_study`` (a sweep too), which
    streams the runs to disk in parallel and writes the folder ``mission-sim`` writes:
    summary, paired table, figures and report.html (``options``: ``run_study``'s).
    """
    if out is not None:
        from mission.folders import run_study

        return run_study(scenario, out, runs=runs, **options)
    if options:
        raise TypeError(f"mission.run: {', '.join(options)} need out=DIR (a study on disk)")
    import pandas as pd

    from mission.engine.choose import run_runs
    from mission.run_frames import frame

    if scenario.sweep is not None:
        raise ValueError(
            "mission.run takes a single scenario in memory; expand_sweep() gives its "
            "cells, or pass out=DIR to run the whole sweep to disk"
        )
    results = run_runs(scenario, list(range(runs or scenario.runs)))
    frames = [frame(r.columns) for r in results]
    return Results(scenario, pd.concat(frames, ignore_index=True))
