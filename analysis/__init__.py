"""Reading mission-sim results: ledgers -> statistics, figures and reports.

Depends only on pandas, numpy, scipy, matplotlib and rich, never on the simulator,
so anyone holding the CSV result folders can run it.

``load`` and ``load_trace`` are the ledger package's readers (``ledger.read``), which
need only pandas; the other names are imported on first use, since statistics and
figures bring in scipy and matplotlib (about a second, and memory that the simulator's
worker processes, forked before the analysis, do not need).
"""

from __future__ import annotations

from analysis.lazy import lazy_exports
from ledger.read import load, load_trace

_HOMES = {
    "Report": "analysis.tables",
    "analyze": "analysis.tables",
    "render": "analysis.report_text",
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
