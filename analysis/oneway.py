"""ANOVA and Tukey HSD of mean regret per event across policies, by run or by event.

Split from ``analysis.stats`` (which re-exports these names). One observation per run
is the independent unit of a Monte Carlo study; one per event index is the study's
unit (its F(4, 10074)), reported beside it and labelled, never instead of it.

The tests are ``scipy.stats``', imported where they are computed, not with this module:
the figure workers import it, and scipy.stats costs a process about a second of CPU.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.numbers import fmt
from analysis.runs import per_run
from ledger.contract import EVENT, POLICY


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
            f"F({self.df_between}, {self.df_within}) = {fmt(self.f)}, "
            f"p {p_relation(self.p)}, eta\u00b2 = {self.eta_squared:.3f}"
        )


def p_relation(p: float) -> str:
    """'= 0.012' or '< 1e-16', for 'p <relation>' in running text."""
    text = format_p(p)
    return text if text.startswith("<") else f"= {text}"


def format_p(p: float, floor: float = 1e-16) -> str:
    """``p`` to 3 digits, or ``< floor`` below the digits the test keeps."""
    if not np.isfinite(p):
        return "n/a"
    return f"< {floor:.0e}" if p < floor else f"{p:.3g}"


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
    """One-way ANOVA (``scipy.stats.f_oneway``), one observation per (policy, run): that
    run's mean regret per event.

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
    from scipy import stats  # here: the figure workers import this module too

    with warnings.catch_warnings():
        # every group constant: scipy answers F = inf (or NaN for one value throughout)
        # and warns; the answer is the table's
        warnings.simplefilter("ignore", stats.ConstantInputWarning)
        result = stats.f_oneway(*groups)
    f, p = float(result.statistic), float(result.pvalue)
    # SS_between / SS_total, from F = (SS_between / df_between) / (SS_within / df_within)
    eta = 1.0 if f == math.inf else f * df_between / (f * df_between + df_within)
    return AnovaResult(f, df_between, df_within, p, eta, k, n, unit)


#: the absolute error scipy allows its studentized range's cdf (``epsabs`` of its
#: integral): Tukey's p is 1 - cdf there, so a smaller p is rounding (1e-14 where the
#: true p is 1e-200) and is printed as "< 1e-11"
TUKEY_P_FLOOR = 1e-11

TUKEY_COLUMNS = ("policy_a", "policy_b", "mean_diff", "ci_low", "ci_high", "p", "significant")


def tukey(
    ledger: pd.DataFrame | None, level: float = 0.95, runs: pd.DataFrame | None = None
) -> pd.DataFrame:
    """Tukey HSD (``scipy.stats.tukey_hsd``, Tukey-Kramer for unequal sizes) on the runs'
    mean regret per event, one row per unordered pair.

    mean_diff = mean(policy_a) - mean(policy_b); significant when p < 1 - level.
    """
    if not 0 < level < 1:
        raise ValueError(f"Tukey HSD: the confidence level must be in (0, 1), not {level}")
    names, groups = _groups(ledger, runs)
    if len(groups) < 2 or any(len(g) < 2 for g in groups):
        return pd.DataFrame(columns=list(TUKEY_COLUMNS))
    if any(np.isinf(g).any() for g in groups):
        raise ValueError("Tukey HSD: a policy's mean regret per run is infinite")
    from scipy import stats  # here: the figure workers import this module too

    # zero variance within every group: |d| / 0 = inf gives p = 0, 0 / 0 a NaN p
    with np.errstate(divide="ignore", invalid="ignore"):
        result = stats.tukey_hsd(*groups)
        interval = result.confidence_interval(level)
    i, j = np.triu_indices(len(groups), 1)  # the pairs in ``combinations`` order
    p = result.pvalue[i, j]
    return pd.DataFrame(
        {
            "policy_a": [names[a] for a in i],
            "policy_b": [names[b] for b in j],
            "mean_diff": result.statistic[i, j],
            "ci_low": interval.low[i, j],
            "ci_high": interval.high[i, j],
            "p": p,
            "significant": p < 1 - level,
        },
        columns=list(TUKEY_COLUMNS),
    )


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
