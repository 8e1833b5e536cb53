"""One row per (policy, run): the unit every run-level statistic starts from.

Shared by ``analysis.stats`` (summary, curves, crossover), ``analysis.oneway`` (ANOVA,
Tukey) and ``analysis.paired`` (paired differences), so none of them imports another.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
from scipy import special

from ledger.contract import (
    ASLEEP,
    CUM_REGRET,
    EVENT,
    POLICY,
    REGRET,
    REWARD,
    RUN,
    RUNS_COLUMNS,
    RUNS_KEPT_COLUMNS,
)


def policy_order(ledger: pd.DataFrame) -> list[str]:
    """Policies in order of first appearance (the scenario's order)."""
    return [str(p) for p in pd.unique(ledger[POLICY])]


def _with_ordered_policy(ledger: pd.DataFrame, columns: list[str]) -> pd.DataFrame:
    """The needed columns with `policy` as a category in appearance order.

    Group-bys on it then come out in the scenario's order without re-sorting,
    whatever dtype (str, object, category) the caller's frame used.
    """
    order = policy_order(ledger)
    frame = ledger[columns]
    col = frame[POLICY]
    if isinstance(col.dtype, pd.CategoricalDtype):
        # Re-coding a category is cheap; converting millions of rows to str is not.
        col = col.cat.rename_categories([str(c) for c in col.cat.categories])
        frame[POLICY] = col.cat.set_categories(order)
    else:
        frame[POLICY] = pd.Categorical(col, categories=order)
    return frame


def per_run(ledger: pd.DataFrame) -> pd.DataFrame:
    """One row per (policy, run): events, sums, final cumulative regret."""
    cols = [POLICY, RUN, EVENT, REGRET]
    cols += [c for c in (CUM_REGRET, REWARD, ASLEEP) if c in ledger.columns]
    frame = _with_ordered_policy(ledger, cols)
    grouped = frame.groupby([POLICY, RUN], observed=True, sort=True)
    agg = {"events": (EVENT, "size"), "regret_sum": (REGRET, "sum")}
    if REWARD in frame:
        agg["reward_sum"] = (REWARD, "sum")
    if ASLEEP in frame:
        agg["asleep_sum"] = (ASLEEP, "sum")
    out = grouped.agg(**agg)
    if CUM_REGRET in frame:
        # The row with the largest event index holds the run's final cumulative regret;
        # this does not depend on the ledger's row order.
        last = grouped[EVENT].idxmax()
        out["final_cum_regret"] = frame.loc[last.to_numpy(), CUM_REGRET].to_numpy()
    else:
        out["final_cum_regret"] = out["regret_sum"]
    out["mean_regret"] = out["regret_sum"] / out["events"]
    return out.reset_index()


def run_rows(runs: pd.DataFrame) -> pd.DataFrame:
    """runs.csv's ``RUNS_COLUMNS`` of ``per_run``'s rows (in their order)."""
    events = runs["events"].to_numpy(dtype=float)
    return pd.DataFrame(
        {
            POLICY: runs[POLICY].astype(str).to_numpy(),
            RUN: runs[RUN].astype(np.int64).to_numpy(),
            "events": runs["events"].astype(np.int64).to_numpy(),
            "final_regret": runs["final_cum_regret"].to_numpy(),
            "total_reward": runs["reward_sum"].to_numpy(),
            "regret_per_event": runs["final_cum_regret"].to_numpy() / events,
            "reward_per_event": runs["reward_sum"].to_numpy() / events,
        }
    )[list(RUNS_COLUMNS)]


def kept_runs(runs: pd.DataFrame) -> pd.DataFrame:
    """runs.csv of a folder that keeps runs only (``output.keep: runs``): ``run_rows``
    and the sums ``RUNS_KEPT_COLUMNS``, from which ``from_kept_runs`` gives ``runs``
    back. A worker calls it with ``per_run`` of its run's columns in memory."""
    table = run_rows(runs)
    table["regret_sum"] = runs["regret_sum"].to_numpy(dtype=float)
    asleep = runs["asleep_sum"] if "asleep_sum" in runs else np.zeros(len(runs))
    table["asleep_sum"] = np.asarray(asleep).astype(np.int64)
    return table[[*RUNS_COLUMNS, *RUNS_KEPT_COLUMNS]]


def from_kept_runs(table: pd.DataFrame) -> pd.DataFrame:
    """``per_run``'s frame from a runs-only folder's runs.csv (``kept_runs``): the same
    columns and values (``mean_regret`` by the same division), policies as a category
    in their order of appearance."""
    order = list(dict.fromkeys(table[POLICY].astype(str)))
    out = pd.DataFrame(
        {
            POLICY: pd.Categorical(table[POLICY].astype(str), categories=order),
            RUN: table[RUN].to_numpy(dtype=np.int64),
            "events": table["events"].to_numpy(dtype=np.int64),
            "regret_sum": table["regret_sum"].to_numpy(dtype=float),
            "reward_sum": table["total_reward"].to_numpy(dtype=float),
            "asleep_sum": table["asleep_sum"].to_numpy(dtype=np.int64),
            "final_cum_regret": table["final_regret"].to_numpy(dtype=float),
        }
    )
    out["mean_regret"] = out["regret_sum"] / out["events"]
    return out.sort_values([POLICY, RUN], kind="stable").reset_index(drop=True)


def t_quantile(q: float, df: np.ndarray | float) -> np.ndarray | float:
    """Student's t quantile: ``scipy.stats.t.ppf(q, df)``, bit for bit (it is the function
    that ``t.ppf`` calls), without importing scipy.stats, a second of CPU for a process
    that only draws figures. NaN where df <= 0 or is NaN, as ``t.ppf`` gives."""
    return special.stdtrit(df, q)


def t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float, float]:
    """Mean and two-sided t confidence interval (NaN bounds with fewer than 2 values)."""
    values = np.asarray(values, dtype=float)
    n = len(values)
    mean = float(values.mean()) if n else math.nan
    if n < 2:
        return mean, math.nan, math.nan
    half = t_quantile(0.5 + level / 2, n - 1) * values.std(ddof=1) / math.sqrt(n)
    return mean, mean - half, mean + half


def run_mean_ci(
    ledger: pd.DataFrame | None, level: float = 0.95, runs: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Per policy: mean over runs of the run's mean regret per event, with t CI.

    ``runs`` is ``per_run(ledger)`` when the caller has it already (``ledger`` may
    then be None).
    """
    runs = per_run(ledger) if runs is None else runs
    rows = []
    for policy, group in runs.groupby(POLICY, observed=True, sort=True):
        mean, low, high = t_interval(group["mean_regret"].to_numpy(), level)
        rows.append(
            {
                POLICY: str(policy),
                "runs": len(group),
                "mean": mean,
                "ci_low": low,
                "ci_high": high,
            }
        )
    return pd.DataFrame(rows)
