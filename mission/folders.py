"""``mission.run(..., out=DIR)`` and ``mission.run_study``: a study written to a folder
exactly as ``mission-sim`` writes it (ledger streamed to disk, then summary.csv,
paired.csv, anova.csv, runs.csv, figures and report.html), through the CLI's own code
(``mission.cli.run.run_scenario``), so that the two cannot drift apart."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from mission import Results
    from mission.config import Scenario


class StudyFailed(RuntimeError):
    """A study that wrote no results: bad input (another study's folder, a memory
    estimate over what is available), every run failed, or the disk refused the
    ledger. ``code`` is the exit code ``mission-sim`` gives; the reason was printed on
    stderr, as the CLI prints it."""

    def __init__(self, code: int, folder: Path) -> None:
        self.code, self.folder = code, folder
        super().__init__(
            f"the study in {folder} wrote no results (exit code {code}; the reason is "
            "printed above, on stderr)"
        )


def run_study(
    scenario: Scenario,
    out: str | Path,
    *,
    runs: int | None = None,
    jobs: int | None = None,
    resume: bool = False,
    force: bool = False,
    figures: bool = True,
    ignore_memory: bool = False,
    quiet: bool = False,
) -> Results:
    """Run ``scenario`` (a study or a sweep) into ``out`` as ``mission-sim`` does and
    return its ``Results``: the summary and paired tables as DataFrames, the folder and
    the report's path; the ledger stays on disk (``Results.read_ledger``).

    ``runs`` overrides the scenario's; ``jobs``: worker processes (default: every
    core); ``resume``, ``force``, ``figures`` and ``ignore_memory`` as the CLI's
    ``--resume``, ``--force``, ``--no-figures`` and ``--ignore-memory``. The report is
    printed unless ``quiet``. Raises ``StudyFailed`` when no results were written
    (the reason on stderr) and ``KeyboardInterrupt`` when stopped; a study in which
    some runs failed returns, with ``Results.ok`` False.
    """
    from rich.console import Console

    from ledger.contract import SUMMARY_FILE
    from mission import Results
    from mission.cli.run import run_scenario
    from mission.cli.shared import EXIT_FAILED_RUNS, EXIT_INTERRUPTED, EXIT_TERMINATED

    if jobs is not None and jobs < 1:
        raise ValueError(f"jobs: got {jobs} (expected a whole number >= 1)")
    if runs is not None and runs != scenario.runs:
        from mission.config import Scenario

        scenario = Scenario.from_dict({**scenario.resolved(), "runs": runs}, "<mission.run>")
    folder = Path(out)
    args = argparse.Namespace(
        out=folder,
        jobs=jobs,
        resume=resume,
        force=force,
        scheduler=None,
        no_figures=not figures,
        ignore_memory=ignore_memory,
    )
    backend = _plotting_backend()
    try:
        code = run_scenario(args, scenario, folder, Console(quiet=quiet))
    finally:
        _restore_backend(backend)
    if code in (EXIT_INTERRUPTED, EXIT_TERMINATED):
        raise KeyboardInterrupt(f"the study in {folder} was stopped; its finished runs are kept")
    if code not in (0, EXIT_FAILED_RUNS) or not (folder / SUMMARY_FILE).is_file():
        raise StudyFailed(code, folder)
    return Results.from_folder(scenario, folder, ok=code == 0)


def _plotting_backend() -> str | None:
    """The notebook's matplotlib backend (inline, say), before the analysis draws its
    files with Agg (``matplotlib.use("Agg")``, which would leave the notebook's own
    plots undisplayed)."""
    import os
    import sys

    if "matplotlib" in sys.modules:
        return str(sys.modules["matplotlib"].get_backend())
    return os.environ.get("MPLBACKEND")


def _restore_backend(backend: str | None) -> None:
    import sys

    if not backend or backend.lower() == "agg" or "matplotlib" not in sys.modules:
        return
    import matplotlib.pyplot as plt

    if str(plt.get_backend()).lower() == backend.lower():
        return
    shell = _ipython()
    if shell is not None and "inline" in backend:
        # IPython's own switch, which also hooks the display of figures to each cell
        shell.run_line_magic("matplotlib", "inline")
    else:
        plt.switch_backend(backend)


def _ipython():
    import sys

    if "IPython" not in sys.modules:
        return None
    from IPython import get_ipython

    return get_ipython()
