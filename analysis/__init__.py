"""Reading mission-sim results: ledgers -> statistics, figures and reports.

Depends only on pandas, numpy, scipy, matplotlib and rich, never on the simulator,
so anyone holding the CSV result folders can run it.

The names below are imported on first use: ``analysis.load`` alone needs only
pandas, while statistics and figures bring in scipy and matplotlib (about a
second, and memory that the simulator's worker processes, forked before the
analysis, do not need).
"""

from __future__ import annotations

# Imported now, not on first use: the submodule analysis.load shares the function's
# name, and importing it would otherwise leave ``analysis.load`` the module.
from analysis.lazy import lazy_exports
from analysis.load import load, load_trace

_HOMES = {
    "Report": "analysis.tables",
    "analyze": "analysis.tables",
    "render": "analysis.tables",
    "write_figures": "analysis.figures",
    "anova": "analysis.stats",
    "crossover": "analysis.stats",
    "regret_curves": "analysis.stats",
    "summary_table": "analysis.stats",
    "tukey": "analysis.stats",
}

__all__ = [
    "Report",
    "analyze",
    "anova",
    "crossover",
    "load",
    "load_trace",
    "regret_curves",
    "render",
    "summary_table",
    "tukey",
    "write_figures",
]


__getattr__, __dir__ = lazy_exports(__name__, globals(), _HOMES)
