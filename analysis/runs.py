"""One row per (policy, run): the unit every run-level statistic starts from.

Shared by ``analysis.stats`` (summary, curves, crossover), ``analysis.oneway`` (ANOVA,
Tukey) and ``analysis.paired`` (paired differences), so none of them imports another.

Where Numba works and the ledger's columns allow it (``dense_cells``), the group-by
sums are made by :mod:`analysis.digest_kernel` instead of pandas, with the same bits.
"""

from __future__ import annotations

import functools
import math
import sys
from types import ModuleType

import numpy as np
import pandas as pd
from scipy import special

from ledger.contract import ASLEEP, CUM_REGRET, EVENT, POLICY, REGRET, REWARD, RUN
from policies import compiled

#: the integer dtypes a group-by key may have for the compiled sums (digest_kernel's types)
KEY_DTYPES = (np.dtype(np.int32), np.dtype(np.int64))
_FLOAT = np.dtype(np.float64)


def compiled_kernels() -> ModuleType | None:
    """:mod:`analysis.digest_kernel` where Numba already runs in this process, else None
    (and None where Numba is not installed or fails: :func:`policies.compiled.load`).

    Starting Numba costs a process about 1 s of CPU, which these kernels repay only
    from about 7 million ledger rows (0.17 us a row). A study's main process has
    started it for the simulator's kernels before its digest, and loading these then
    takes about 0.07 s; ``analyze`` of a ledger file keeps the pandas code, unless
    something in the process imported Numba first."""
    return _load_kernels() if "numba" in sys.modules else None


@functools.cache
def _load_kernels() -> ModuleType | None:
    return compiled.load("analysis.digest_kernel", "the ledger's group-by sums are made")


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


def dense_cells(
    ledger: pd.DataFrame, key: str, kernels: ModuleType
) -> tuple[np.ndarray, np.ndarray, list[str], int, int] | None:
    """Each row's (policy, ``key``) cell as a dense integer, numbered in the order of a
    sorted group-by on the policy in appearance order and ``key``: (cells, row counts,
    policy order, ``key``'s lowest value, its width); None where that would not be
    the pandas grouping exactly (policy not a category or missing, ``key`` not an int32
    or int64 column, sparse keys) or the ledger is empty."""
    column = ledger[POLICY]
    values = ledger[key].to_numpy()
    if not len(ledger) or not isinstance(column.dtype, pd.CategoricalDtype) or column.cat.ordered:
        return None
    if values.dtype not in KEY_DTYPES:
        return None
    names = [str(c) for c in column.cat.categories]
    seen = kernels.first_seen(column.array.codes, len(names))
    if seen is None or len(set(names)) < len(names):
        return None
    order = [names[c] for c in seen]  # policy_order's, without pd.unique's hash table
    lut = np.full(len(names), -1, dtype=np.int64)
    lut[seen] = np.arange(len(seen))
    low, width = int(values.min()), int(values.max()) - int(values.min()) + 1
    if len(order) * width > min(4 * len(values) + 4096, 2**31 - 1):
        return None
    cells = np.empty(len(values), dtype=np.int32)
    if not kernels.cells(column.array.codes, lut, values, low, width, cells):
        return None
    return cells, np.zeros(len(order) * width, dtype=np.int64), order, low, width


def cell_keys(
    present: np.ndarray, order: list[str], low: int, width: int, dtype: np.dtype
) -> tuple[pd.Categorical, np.ndarray]:
    """The (policy, key) of each cell of ``present`` (``dense_cells``' numbering)."""
    policy = pd.Categorical.from_codes(present // width, categories=order)
    return policy, (present % width + low).astype(dtype)


def _compiled_per_run(ledger: pd.DataFrame, kernels: ModuleType) -> pd.DataFrame | None:
    """``per_run`` by the compiled kernel, or None where the columns do not allow it."""
    has = {c: c in ledger.columns for c in (CUM_REGRET, REWARD, ASLEEP)}
    floats = [REGRET] + [c for c in (CUM_REGRET, REWARD) if has[c]]
    if any(ledger[c].dtype != _FLOAT for c in floats) or ledger[EVENT].dtype not in KEY_DTYPES:
        return None
    if has[ASLEEP] and ledger[ASLEEP].dtype != np.dtype(bool):
        return None
    if not ledger.index.is_unique:  # idxmax's labels would not name one row each
        return None
    placed = dense_cells(ledger, RUN, kernels)
    if placed is None:
        return None
    cells, n, order, low, width = placed
    none = np.zeros(0)
    reward = ledger[REWARD].to_numpy() if has[REWARD] else none
    asleep = ledger[ASLEEP].to_numpy() if has[ASLEEP] else np.zeros(0, dtype=bool)
    sums = np.zeros((2, len(n)))
    asleep_n, last = np.zeros(len(n), dtype=np.int64), np.zeros(len(n), dtype=np.int64)
    event, regret = ledger[EVENT].to_numpy(), ledger[REGRET].to_numpy()
    if not kernels.run_table(cells, event, regret, reward, asleep, n, sums, asleep_n, last):
        return None
    present = np.flatnonzero(n)
    policy, run = cell_keys(present, order, low, width, ledger[RUN].dtype)
    out = pd.DataFrame({POLICY: policy, RUN: run, "events": n[present]})
    out["regret_sum"] = sums[0, present]
    if has[REWARD]:
        out["reward_sum"] = sums[1, present]
    if has[ASLEEP]:
        out["asleep_sum"] = asleep_n[present]
    if has[CUM_REGRET]:
        out["final_cum_regret"] = ledger[CUM_REGRET].to_numpy()[last[present]]
    else:
        out["final_cum_regret"] = out["regret_sum"]
    out["mean_regret"] = out["regret_sum"] / out["events"]
    return out


def per_run(ledger: pd.DataFrame, use_kernel: bool = True) -> pd.DataFrame:
    """One row per (policy, run): events, sums, final cumulative regret.

    ``use_kernel``: sum with the compiled kernel where Numba works and the columns
    allow it (the same bits as the pandas group-by, tested)."""
    kernels = compiled_kernels() if use_kernel else None
    if kernels is not None:
        out = _compiled_per_run(ledger, kernels)
        if out is not None:
            return out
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
