"""Reading mission-sim results: ledgers -> statistics, figures and reports.

Depends only on pandas, numpy, scipy, matplotlib and rich, never on the simulator,
so anyone holding the CSV result folders can run it.
"""

from analysis.figures import write_figures
from analysis.load import load, load_trace
from analysis.report import Report, analyze, render
from analysis.stats import anova, crossover, regret_curves, summary_table, tukey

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
