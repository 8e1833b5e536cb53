"""ANOVA and Tukey HSD of mean regret per event across policies, by run or by event.

Split from ``analysis.stats`` (which re-exports these names). One observation per run
is the independent unit of a Monte Carlo study; one per event index is the study's
unit (its F(4, 10074)), reported beside it and labelled, never instead of it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import combinations

import numpy as np
import pandas as pd
from scipy import special

from analysis import tukey_range
from analysis.contract import EVENT, POLICY
from analysis.runs import per_run


@dataclass(frozen=True, slots=True)
class AnovaResult:
    """One-way ANOVA of mean regret per event across policies.

    ``unit`` is the unit of observation: ``"run"`` (one value per policy and run: the
    run's mean regret per event; runs are independent) or ``"event"`` (one value per
    policy and event index: the mean over runs of that event's regret, the study's
    F(4, 10074); consecutive events are autocorrelated, so its F overstates the
    evidence, see docs/reproduction.md).
    """

    f: float
    df_between: int
    df_within: int
    p: float
    eta_squared: float
    n_groups: int
    n_obs: int
    unit: str = "run"

    def text(self) -> str:
        return (
            f"F({self.df_between}, {self.df_within}) = {self.f:.4g}, "
            f"p {p_relation(self.p)}, eta\u00b2 = {self.eta_squared:.3f}"
        )


def p_relation(p: float) -> str:
    """'= 0.012' or '< 1e-16', for 'p <relation>' in running text."""
    text = format_p(p)
    return text if text.startswith("<") else f"= {text}"


def format_p(p: float) -> str:
    if not np.isfinite(p):
        return "n/a"
    return "< 1e-16" if p < 1e-16 else f"{p:.3g}"


def _groups(
    ledger: pd.DataFrame | None, runs: pd.DataFrame | None = None
) -> tuple[list[str], list[np.ndarray]]:
    runs = per_run(ledger) if runs is None else runs
    names, groups = [], []
    for policy, group in runs.groupby(POLICY, observed=True, sort=True):
        names.append(str(policy))
        groups.append(group["mean_regret"].to_numpy(dtype=float))
    return names, groups


def anova(ledger: pd.DataFrame | None, runs: pd.DataFrame | None = None) -> AnovaResult:
    """One-way ANOVA, one observation per (policy, run): that run's mean regret per event.

    eta squared = SS_between / SS_total. Undefined results (fewer than two policies,
    or no variance at all) are NaN rather than an exception.
    """
    _, groups = _groups(ledger, runs)
    return _one_way(groups, "run")


def _event_groups(curves: pd.DataFrame) -> tuple[list[str], list[np.ndarray]]:
    names, groups = [], []
    for policy, group in curves.groupby(POLICY, observed=True, sort=True):
        names.append(str(policy))
        # in event order, for the autocorrelation
        groups.append(group.sort_values(EVENT)["regret_mean"].to_numpy(dtype=float))
    return names, groups


def anova_per_event(curves: pd.DataFrame) -> AnovaResult:
    """One-way ANOVA, one observation per (policy, event index): the mean over runs of
    that event's regret (``regret_curves``' ``regret_mean``).

    This is the unit the study's F(4, 10074) implies (5 policies x about 2,016 events).
    It treats ~2,000 autocorrelated means per policy as independent observations, so
    its F and p overstate the evidence; ``anova`` (one value per run) does not.
    """
    _, groups = _event_groups(curves)
    return _one_way(groups, "event")


def lag1_autocorrelation(curves: pd.DataFrame) -> dict[str, float]:
    """Per policy: the lag-1 autocorrelation of its per-event mean regret series
    (NaN with fewer than three events or a constant series)."""
    out = {}
    for name, values in zip(*_event_groups(curves), strict=True):
        if len(values) < 3:
            out[name] = math.nan
            continue
        d = values - values.mean()
        denom = float((d * d).sum())
        out[name] = float((d[1:] * d[:-1]).sum() / denom) if denom > 0 else math.nan
    return out


def _one_way(groups: list[np.ndarray], unit: str) -> AnovaResult:
    k = len(groups)
    n = int(sum(len(g) for g in groups))
    df_between, df_within = k - 1, n - k
    if k < 2 or df_within < 1:
        return AnovaResult(math.nan, df_between, df_within, math.nan, math.nan, k, n, unit)
    values = np.concatenate(groups)
    grand = values.mean()
    ss_total = float(((values - grand) ** 2).sum())
    ss_between = float(sum(len(g) * (g.mean() - grand) ** 2 for g in groups))
    eta = ss_between / ss_total if ss_total > 0 else math.nan
    if ss_total - ss_between <= 0:
        # Zero within-group variance: F is infinite or undefined; scipy would warn.
        f = math.inf if ss_between > 0 else math.nan
        p = 0.0 if ss_between > 0 else math.nan
    else:
        f, p = _f_oneway(groups)
    return AnovaResult(f, df_between, df_within, p, eta, k, n, unit)


def _f_oneway(groups: list[np.ndarray]) -> tuple[float, float]:
    """``scipy.stats.f_oneway(*groups)`` (1-D groups), term by term in scipy's own
    arithmetic (scipy 1.17: the same offset, sums, order and ``special.fdtrc``), so the
    same bits, without importing scipy.stats: about 0.75 s of CPU in the main process
    while the study's workers want both cores.
    """
    if any(len(g) == 0 for g in groups):
        return math.nan, math.nan  # scipy: too small, NaN
    alldata = np.concatenate(groups)
    bign = alldata.shape[-1]
    # scipy's own guards, before the sums: every group constant gives F = inf, and one
    # value throughout gives NaN, whatever the rounding left in the sums of squares
    all_const = all(bool(np.all(np.diff(g) == 0)) for g in groups)
    all_same_const = bool(np.all(np.diff(alldata) == 0))
    # centred on the grand mean, as scipy does: 1e6 + noise keeps its digits
    offset = np.mean(alldata, axis=-1, keepdims=True)
    alldata = alldata - offset
    normalized_ss = np.sum(alldata, axis=-1) ** 2.0 / bign
    sstot = np.vecdot(alldata, alldata, axis=-1) - normalized_ss
    ssbn = 0
    for g in groups:
        ssbn = ssbn + np.sum(g - offset, axis=-1) ** 2.0 / g.shape[-1]
    ssbn = ssbn - normalized_ss
    sswn = sstot - ssbn
    msb = ssbn / (len(groups) - 1)
    msw = sswn / (bign - len(groups))
    with np.errstate(divide="ignore", invalid="ignore"):
        f = msb / msw
    if all_same_const:
        f = np.float64(math.nan)
    elif all_const:
        f = np.float64(math.inf)
    p = special.fdtrc(len(groups) - 1, bign - len(groups), f)
    return float(f), float(p)


TUKEY_COLUMNS = ("policy_a", "policy_b", "mean_diff", "ci_low", "ci_high", "p", "significant")


def tukey(
    ledger: pd.DataFrame | None, level: float = 0.95, runs: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Tukey HSD on the runs' mean regret per event, one row per unordered pair.

    mean_diff = mean(policy_a) - mean(policy_b); significant when p < 1 - level.
    """
    names, groups = _groups(ledger, runs)
    if len(groups) < 2 or any(len(g) < 2 for g in groups):
        return pd.DataFrame(columns=list(TUKEY_COLUMNS))
    diff, low, high, p = _tukey_hsd(groups, level)
    rows = [
        {
            "policy_a": names[i],
            "policy_b": names[j],
            "mean_diff": float(diff[n]),
            "ci_low": float(low[n]),
            "ci_high": float(high[n]),
            "p": float(p[n]),
            "significant": bool(p[n] < 1 - level),
        }
        for n, (i, j) in enumerate(combinations(range(len(names)), 2))
    ]
    return pd.DataFrame(rows, columns=list(TUKEY_COLUMNS))


def _tukey_hsd(
    groups: list[np.ndarray], level: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``scipy.stats.tukey_hsd(*groups)`` and its ``confidence_interval(level)``, term
    by term in scipy's own arithmetic (Tukey-Kramer standard errors for unequal sizes),
    for the pairs i < j in ``combinations`` order, with the studentized range from
    ``analysis.tukey_range`` instead of scipy's adaptive integration (0.3 s of CPU per table for
    4 policies x 500 runs, 1.6 s for 11).
    """
    if not 0 < level < 1:
        raise ValueError(f"Tukey HSD: the confidence level must be in (0, 1), not {level}")
    if any(np.isinf(g).any() for g in groups):
        raise ValueError("Tukey HSD: a policy's mean regret per run is infinite")
    k = len(groups)
    means = np.asarray([np.mean(g) for g in groups])
    sizes = np.asarray([g.size for g in groups])
    df = int(np.sum(sizes)) - k
    mse = np.sum(np.asarray([np.var(g, ddof=1) for g in groups]) * (sizes - 1)) / df
    i, j = np.triu_indices(k, 1)
    stand_err = np.sqrt((1 / sizes[i] + 1 / sizes[j]) * mse / 2)
    diff = means[i] - means[j]
    # zero variance within every group: |d| / 0 = inf gives p = 0, 0 / 0 a NaN p, as scipy
    with np.errstate(divide="ignore", invalid="ignore"):
        p = tukey_range.sf(np.abs(diff) / stand_err, k, df)
    radius = tukey_range.quantile(level, k, df) * stand_err
    return diff, diff - radius, diff + radius, p


def compact_letters(means: dict[str, float], pairs: pd.DataFrame) -> dict[str, str]:
    """Compact letter display: policies sharing a letter do not differ significantly.

    Insert-and-absorb (Piepho 2004): start with one set of all policies, split every
    set holding a significantly different pair, drop sets contained in others.
    Letters are assigned from the lowest mean upwards.
    """
    names = sorted(means, key=lambda k: means[k])
    sets: list[set[str]] = [set(names)]
    for row in pairs.itertuples(index=False):
        if not row.significant:
            continue
        a, b = str(row.policy_a), str(row.policy_b)
        new_sets: list[set[str]] = []
        for s in sets:
            if a in s and b in s:
                new_sets.extend([s - {a}, s - {b}])
            else:
                new_sets.append(s)
        sets = [s for s in new_sets if s and not any(s < t for t in new_sets)]
        sets = [s for i, s in enumerate(sets) if s not in sets[:i]]
    sets.sort(key=lambda s: min(names.index(n) for n in s))
    letters = {n: "" for n in names}
    for i, s in enumerate(sets):
        for n in s:
            letters[n] += chr(ord("a") + i) if i < 26 else f"[{i}]"
    return letters
