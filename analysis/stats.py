"""Statistics of the study's experiments, computed from ledger columns only.

Every aggregate is a vectorised group-by over (policy, run) or (policy, event);
loops only run over policies or sweep cells, never over ledger rows. The per-run
table is ``analysis.runs``; ANOVA and Tukey are ``analysis.oneway`` (their names are
re-exported here, where callers have always found them).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd

from analysis.oneway import TUKEY_COLUMNS as TUKEY_COLUMNS
from analysis.oneway import AnovaResult as AnovaResult
from analysis.oneway import anova as anova
from analysis.oneway import compact_letters as compact_letters
from analysis.oneway import format_p as format_p
from analysis.oneway import p_relation as p_relation
from analysis.oneway import tukey as tukey
from analysis.runs import _with_ordered_policy, policy_order, t_interval
from analysis.runs import per_run as per_run
from analysis.runs import run_mean_ci as run_mean_ci
from ledger.contract import (
    ACTOR,
    ASLEEP,
    CELL,
    CUM_REGRET,
    EVENT,
    HOURS,
    LOCATION,
    N_ACTORS,
    N_SUBTASKS,
    ORACLE_ACTOR,
    POLICY,
    REGRET,
    RUN,
    SUBTASK,
)

DEFAULT_POLICY = "linucb_hybrid"
DEFAULT_REFERENCE = "informed_static"
DEFAULT_Z = 5.0


# --------------------------------------------------------------------------- curves


def event_moments(ledger: pd.DataFrame, spread: str) -> pd.DataFrame:
    """Per policy and event: n, and the mean and ``spread`` ("std" or "var") over runs
    of cum_regret and regret (columns ``cum_regret_mean``, ``cum_regret_<spread>``, ...),
    and hours_mean when the ledger has `hours`."""
    cols = [POLICY, EVENT, REGRET, CUM_REGRET]
    if HOURS in ledger.columns:
        cols.append(HOURS)
    frame = _with_ordered_policy(ledger, cols)
    grouped = frame.groupby([POLICY, EVENT], observed=True, sort=True)
    agg = {"n": (CUM_REGRET, "count")}
    for column in (CUM_REGRET, REGRET):
        agg[f"{column}_mean"] = (column, "mean")
        agg[f"{column}_{spread}"] = (column, spread)
    if HOURS in frame:
        agg["hours_mean"] = (HOURS, "mean")
    return grouped.agg(**agg).reset_index()


def regret_curves(ledger: pd.DataFrame) -> pd.DataFrame:
    """Per policy and event: mean and standard error over runs of cum_regret and regret.

    Columns: policy, event, n, cum_regret_mean, cum_regret_se, regret_mean, regret_se
    (and hours_mean when the ledger has `hours`). Standard errors are NaN where only
    one run reached the event.
    """
    out = event_moments(ledger, "std")
    root_n = np.sqrt(out["n"].to_numpy(dtype=float))
    out["cum_regret_se"] = out.pop("cum_regret_std") / root_n
    out["regret_se"] = out.pop("regret_std") / root_n
    first = [POLICY, EVENT, "n", "cum_regret_mean", "cum_regret_se", "regret_mean", "regret_se"]
    return out[first + [c for c in out.columns if c not in first]]


def min_runs_per_event(runs: int, setting: int | None = None) -> int:
    """Fewest runs an event index must be reached by to enter per-event statistics.

    ``setting`` is ``analysis.min_runs_per_event`` (at most ``runs``); None: half the
    runs and at least 5, or all of them where there are fewer than 5. In study mode
    every run reaches every event, so nothing is ever left out there.
    """
    if runs <= 0:
        return 1
    if setting is not None:
        return max(1, min(int(setting), runs))
    return max(math.ceil(runs / 2), min(5, runs))


@dataclass(frozen=True)
class ReachedCurves:
    """The regret curves cut to the event indices enough runs reached.

    ``curves``: the rows kept (every policy's events with ``n >= min_runs``);
    ``runs``: the most runs any event has (the study's runs per policy); ``cut``:
    whether any event was left out.
    """

    curves: pd.DataFrame
    min_runs: int
    runs: int
    cut: bool

    def note(self) -> str:
        """What was left out, in words ('' when nothing was)."""
        if not self.cut:
            return ""
        return (
            f"events reached by at least {self.min_runs} of {self.runs} runs "
            "(analysis.min_runs_per_event)"
        )


def reached_curves(curves: pd.DataFrame, setting: int | None = None) -> ReachedCurves:
    """``curves`` (``regret_curves``) without the event indices too few runs reached."""
    if "n" not in curves.columns:  # hand-made curves: runs unknown, nothing to cut
        return ReachedCurves(curves, 1, 0, False)
    runs = int(curves["n"].max()) if len(curves) else 0
    need = min_runs_per_event(runs, setting)
    keep = curves["n"].to_numpy() >= need
    kept = curves if keep.all() else curves[keep].reset_index(drop=True)
    return ReachedCurves(kept, need, runs, not keep.all())


def hours_curves(bins: pd.DataFrame, width: float) -> pd.DataFrame:
    """Mean cumulative regret over runs at the end of each time bin of ``width`` hours.

    ``bins`` is a digest's per (policy, run, bin) table. Every run is observed at every
    bin end (its cumulative regret is the sum over the bins up to it, 0 where it had
    no request), so every point has all the runs: unlike event indices, which in task
    mode fewer runs reach the further they go. Columns as ``regret_curves`` (``event``
    is the bin index, ``hours_mean`` its end, in hours).
    """
    rows = []
    last_bin = int(bins["bin"].max()) + 1 if len(bins) else 0
    for policy, group in bins.groupby(POLICY, sort=False, observed=True):
        per_run = group.pivot_table(
            index=RUN, columns="bin", values=REGRET, aggfunc="sum", fill_value=0.0
        ).reindex(columns=range(last_bin), fill_value=0.0)
        cum = per_run.to_numpy(dtype=float).cumsum(axis=1)
        n = cum.shape[0]
        sd = cum.std(axis=0, ddof=1) if n > 1 else np.full(last_bin, np.nan)
        rows.append(
            pd.DataFrame(
                {
                    POLICY: str(policy),
                    EVENT: np.arange(last_bin),
                    "n": n,
                    "cum_regret_mean": cum.mean(axis=0),
                    "cum_regret_se": sd / math.sqrt(n),
                    "hours_mean": (np.arange(last_bin) + 1) * width,
                }
            )
        )
    if not rows:
        return pd.DataFrame(columns=[POLICY, EVENT, "n", "cum_regret_mean", "cum_regret_se"])
    out = pd.concat(rows, ignore_index=True)
    out[POLICY] = pd.Categorical(out[POLICY], categories=list(dict.fromkeys(out[POLICY])))
    return out


# --------------------------------------------------------------------------- summary


SUMMARY_COLUMNS = (
    POLICY,
    "runs",
    "events_per_run",
    "final_cum_regret",
    "ci_low",
    "ci_high",
    "regret_per_event",
    "mean_reward",
    "asleep_share",
    "rank",
)


def summary_table(
    ledger: pd.DataFrame | None, level: float = 0.95, runs: pd.DataFrame | None = None
) -> pd.DataFrame:
    """One row per policy, in the ledger's policy order, ranked by final mean regret.

    - final_cum_regret: mean over runs of the run's last cum_regret, with a two-sided
      t interval at `level` (ci_low, ci_high; NaN with a single run);
    - events_per_run: mean number of events per run;
    - regret_per_event, mean_reward, asleep_share: pooled over all the policy's events;
    - rank: 1 = lowest final mean cumulative regret (ties share the lower rank).

    ``runs`` is ``per_run(ledger)`` when the caller has it already (``ledger`` may
    then be None).
    """
    runs = per_run(ledger) if runs is None else runs
    rows = []
    for policy, group in runs.groupby(POLICY, observed=True, sort=True):
        mean, low, high = t_interval(group["final_cum_regret"].to_numpy(), level)
        events = group["events"].sum()
        rows.append(
            {
                POLICY: str(policy),
                "runs": len(group),
                "events_per_run": float(group["events"].mean()),
                "final_cum_regret": mean,
                "ci_low": low,
                "ci_high": high,
                "regret_per_event": float(group["regret_sum"].sum() / events),
                "mean_reward": float(group["reward_sum"].sum() / events)
                if "reward_sum" in group
                else math.nan,
                "asleep_share": float(group["asleep_sum"].sum() / events)
                if "asleep_sum" in group
                else math.nan,
            }
        )
    table = pd.DataFrame(rows, columns=list(SUMMARY_COLUMNS[:-1]))
    table["rank"] = table["final_cum_regret"].rank(method="min").astype("Int64")
    return table


# --------------------------------------------------------------------------- crossover


@dataclass(frozen=True, slots=True)
class Crossover:
    """Where `policy` becomes and stays significantly better than `reference`.

    event is None when that never happens, or when ``absent`` names a policy of the
    pair that is not in the study at all (nothing was compared); reason always says
    why in words.
    """

    event: int | None
    reason: str
    policy: str
    reference: str
    z: float
    hours: float | None = None
    absent: tuple[str, ...] = ()
    #: "event" (the test at each event index) or "hours" (at each time bin's end:
    #: ``crossover_on_hours``, whose ``event`` is a bin index)
    unit: str = "event"

    def verdict(self) -> str:
        """'event N' ('hour H' on mission time), 'never crossed' or 'not computed' (a
        policy of the pair is absent)."""
        if self.absent:
            return "not computed"
        if self.event is None:
            return "never crossed"
        return f"hour {self.hours:g}" if self.unit == "hours" else f"event {self.event}"


#: how a crossover reason starts when a policy of the pair is not in the study
ABSENT = "absent from the study"


def absent_reason(absent: Sequence[str], present: Sequence[str]) -> str:
    names = " and ".join(repr(a) for a in absent)
    return (
        f"{ABSENT}: {names} {'is' if len(absent) == 1 else 'are'} not among its policies "
        f"({', '.join(present) or 'none'}); set analysis.crossover_policy / "
        f"crossover_reference to policies the scenario runs"
    )


def crossover(
    curves: pd.DataFrame,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
    min_runs: int | None = None,
) -> Crossover:
    """First event e such that, for every event from e to the last one compared,
    mean_p + z*se_p < mean_r - z*se_r (cumulative regret, bands of z standard errors).

    `curves` is `regret_curves(...)` output (a ledger is also accepted). Only events
    both policies reached, each by at least ``min_runs_per_event(runs, min_runs)`` runs,
    are compared (in task mode the runs end at different events, and an event a few
    runs reached says little). An earlier spell below the reference that is later lost
    does not count: the crossing must be permanent.
    """
    if "cum_regret_mean" not in curves.columns:
        curves = regret_curves(curves)
    reached = reached_curves(curves, min_runs)
    return _crossing(reached.curves, policy, reference, z, reached.note(), _at_event, curves)


def crossover_on_hours(
    bins: pd.DataFrame,
    width: float,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
) -> Crossover:
    """The crossover on mission time: the same test at the end of each time bin
    (``hours_curves``), where every run is observed (task mode: runs have the same
    horizon, not the same number of events). ``hours`` is the bin's end; ``event`` None
    means never crossed, otherwise the bin index."""
    curves = hours_curves(bins, width)
    result = _crossing(curves, policy, reference, z, "", _at_hour, curves)
    return dataclasses.replace(result, unit="hours")


def _at_event(row: pd.Series, event: int) -> str:
    return f"event {event}"


def _at_hour(row: pd.Series, event: int) -> str:
    return f"hour {float(row['hours_mean']):g}"


def _crossing(
    curves: pd.DataFrame,
    policy: str,
    reference: str,
    z: float,
    note: str,
    at,
    everything: pd.DataFrame,
) -> Crossover:
    present = policy_order(everything) if len(everything) else []
    absent = tuple(name for name in dict.fromkeys((policy, reference)) if name not in present)
    if absent:
        return Crossover(
            None,
            absent_reason(absent, present),
            policy,
            reference,
            z,
            absent=absent,
        )
    pol = curves[curves[POLICY].astype(str) == policy].set_index(EVENT)
    ref = curves[curves[POLICY].astype(str) == reference].set_index(EVENT)
    events = pol.index.intersection(ref.index).sort_values()
    if len(events) == 0:
        why = "the two policies share no event index"
        return Crossover(None, why + (f" among the {note}" if note else ""), policy, reference, z)
    pol, ref = pol.loc[events], ref.loc[events]
    upper = pol["cum_regret_mean"].to_numpy() + z * pol["cum_regret_se"].to_numpy()
    lower = ref["cum_regret_mean"].to_numpy() - z * ref["cum_regret_se"].to_numpy()
    # NaN bands (a single run) compare False: no significance can be claimed.
    below = upper < lower
    ev = events.to_numpy()
    scope = f" (compared over the {note}: through event {int(ev[-1])})" if note else ""
    last = at(pol.iloc[-1], int(ev[-1]))
    if not below[-1]:
        why = (
            "the standard errors are undefined (one run)"
            if np.isnan(upper[-1] + lower[-1])
            else (
                f"at the last {last.split()[0]} ({last.split()[1]}) {policy} mean + "
                f"{z:g} SE = {upper[-1]:.4g} is not below {reference} mean - {z:g} SE = "
                f"{lower[-1]:.4g}"
            )
        )
        ever = int(below.sum())
        tail = (
            f"; it was significantly below at {ever} earlier {last.split()[0]}(s)" if ever else ""
        )
        return Crossover(
            None,
            f"{policy} never stays significantly below {reference}: {why}{tail}{scope}",
            policy,
            reference,
            z,
        )
    not_below = np.flatnonzero(~below)
    start = 0 if len(not_below) == 0 else int(not_below[-1]) + 1
    event = int(ev[start])
    hours = None
    if "hours_mean" in pol.columns:
        hours = float(pol["hours_mean"].iloc[start])
    reason = (
        f"{policy} stays more than {z:g} SE below {reference} from "
        f"{at(pol.iloc[start], event)} through the last {last.split()[0]} "
        f"({last.split()[1]})"
    )
    earlier = int(below[:start].sum())
    if earlier:
        reason += f"; {earlier} earlier {last.split()[0]}(s) below did not last"
    return Crossover(event, reason + scope, policy, reference, z, hours)


# --------------------------------------------------------------------------- sweeps


def cell_columns(sweep_ledger: pd.DataFrame) -> list[str]:
    """The sweep.csv columns of a loaded sweep (those before `run` if attrs were lost)."""
    cols = sweep_ledger.attrs.get("cell_columns")
    if cols:
        return list(cols)
    columns = list(sweep_ledger.columns)
    return columns[: columns.index(RUN)] if RUN in columns else [CELL]


def crossover_by_cell(
    sweep_ledger: pd.DataFrame,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
) -> pd.DataFrame:
    """One row per sweep cell: its sweep.csv values, the crossover event (NaN if none), why."""
    cols = cell_columns(sweep_ledger)
    rows = []
    for cell, ledger in sweep_ledger.groupby(CELL, observed=True, sort=False):
        rows.append(
            cell_crossover_row(ledger, {c: ledger[c].iloc[0] for c in cols}, policy, reference, z)
        )
        rows[-1][CELL] = str(cell)
    return pd.DataFrame(rows)


def cell_crossover_row(
    ledger: pd.DataFrame | None,
    cell: dict,
    policy: str,
    reference: str,
    z: float,
    curves: pd.DataFrame | None = None,
    min_runs: int | None = None,
) -> dict:
    """The crossover of one cell's ledger as a table row (shared by in-memory and on-disk sweeps).

    ``curves``: the cell's ``regret_curves`` when the caller has them (the ledger is
    then only asked for counts that sweep.csv lacks, and may be None).
    """
    row = dict(cell)
    columns = ledger.columns if ledger is not None else ()
    # Cells whose sweep.csv lacks the counts get them from the ledger itself.
    if N_SUBTASKS not in row and SUBTASK in columns:
        row[N_SUBTASKS] = int(ledger[SUBTASK].nunique())
    if N_ACTORS not in row and ORACLE_ACTOR in columns and ACTOR in columns:
        actors = pd.concat([ledger[ACTOR].astype(str), ledger[ORACLE_ACTOR].astype(str)])
        row[N_ACTORS] = int(actors.nunique())
    curves = regret_curves(ledger) if curves is None else curves
    result = crossover(curves, policy, reference, z, min_runs)
    row["crossover"] = math.nan if result.event is None else float(result.event)
    row["reason"] = result.reason
    return row


#: a cell's crossover where it kept runs only (``output.keep: runs``): never computed
RUNS_ONLY_REASON = "not computed: output.keep: runs keeps no per-event ledger"


def runs_only_row(cell: dict) -> dict:
    """``cell_crossover_row`` of a cell that kept runs only: no crossover, and why."""
    return {**cell, "crossover": math.nan, "reason": RUNS_ONLY_REASON}


# The counts a sweep's crossover is fitted against (columns of sweep.csv).
SCALING_FACTORS = (N_ACTORS, N_SUBTASKS)


@dataclass(frozen=True, slots=True)
class ScalingFit:
    """Least squares crossover ~ a + b*n_actors + c*n_subtasks over crossed cells.

    A count left out of the fit (constant, or not asked for) has a NaN coefficient.
    """

    a: float
    b: float
    c: float
    r_squared: float
    n_used: int
    n_not_crossed: int
    note: str = ""

    def text(self) -> str:
        if not np.isfinite(self.a):
            return f"no fit: {self.note}"
        terms = "".join(
            f" + {coef:.4g} {name}"
            for coef, name in ((self.b, N_ACTORS), (self.c, N_SUBTASKS))
            if np.isfinite(coef)
        )
        s = (
            f"crossover = {self.a:.4g}{terms} "
            f"(R\u00b2 = {self.r_squared:.3f}, {self.n_used} cells, {self.n_not_crossed} not crossed)"
        )
        return f"{s}; {self.note}" if self.note else s


def varying_factors(table: pd.DataFrame) -> list[str]:
    """The counts of SCALING_FACTORS that differ between the table's cells.

    A sweep over anything else (a model parameter, a seed) keeps both counts fixed,
    and a fit against a constant says nothing.
    """
    return [n for n in SCALING_FACTORS if n in table and table[n].nunique() > 1]


def scaling_fit(table: pd.DataFrame, factors: Sequence[str] | None = None) -> ScalingFit:
    """Fit the crossover event linearly in actor and subtask-type counts.

    `factors` limits the fit to some of SCALING_FACTORS (default: both). Cells that
    never crossed are left out (and counted). A predictor that does not vary over
    the used cells cannot be estimated: its coefficient is NaN and the fit uses the
    other one only.
    """
    crossed = table[np.isfinite(table["crossover"].to_numpy(dtype=float))]
    n_not = len(table) - len(crossed)
    names = list(SCALING_FACTORS if factors is None else factors)
    unknown = sorted(set(names) - set(SCALING_FACTORS))
    if unknown:
        raise ValueError(f"cannot fit against {unknown}; known: {list(SCALING_FACTORS)}")
    nan = math.nan
    y = crossed["crossover"].to_numpy(dtype=float)
    varying = [n for n in names if n in crossed and crossed[n].nunique() > 1]
    if len(crossed) < len(varying) + 1 or len(crossed) == 0:
        return ScalingFit(nan, nan, nan, nan, len(crossed), n_not, "too few crossed cells")
    design = np.column_stack(
        [np.ones(len(crossed))] + [crossed[n].to_numpy(dtype=float) for n in varying]
    )
    coef, *_ = np.linalg.lstsq(design, y, rcond=None)
    fitted = design @ coef
    ss_tot = float(((y - y.mean()) ** 2).sum())
    ss_res = float(((y - fitted) ** 2).sum())
    r2 = 1 - ss_res / ss_tot if ss_tot > 0 else nan
    by_name = dict(zip(varying, coef[1:], strict=True))
    fixed = [n for n in names if n not in varying]
    note = f"{', '.join(fixed)} constant over crossed cells" if fixed else ""
    return ScalingFit(
        float(coef[0]),
        float(by_name.get(N_ACTORS, nan)),
        float(by_name.get(N_SUBTASKS, nan)),
        r2,
        len(crossed),
        n_not,
        note,
    )


def relative_row(summary: pd.DataFrame, policy: str, reference: str) -> dict:
    """final regret of policy, of reference, and their ratio from one summary table."""
    final = dict(zip(summary[POLICY], summary["final_cum_regret"], strict=True))
    p, r = final.get(policy, math.nan), final.get(reference, math.nan)
    return {
        "policy_final": p,
        "reference_final": r,
        "ratio": p / r if r and np.isfinite(r) else math.nan,
    }


# --------------------------------------------------------------------------- robustness


@dataclass(frozen=True, slots=True)
class CrossoverComparison:
    """Crossovers of two studies (e.g. baseline vs Dirichlet-perturbed actors)."""

    a: Crossover
    b: Crossover
    difference: int | None  # b.event - a.event, None unless both crossed

    def text(self, labels: tuple[str, str] = ("a", "b")) -> str:
        def one(c: Crossover) -> str:
            return c.verdict().replace("never crossed", "never")

        diff = "n/a" if self.difference is None else f"{self.difference:+d} events"
        return f"{labels[0]}: {one(self.a)}, {labels[1]}: {one(self.b)}, difference {diff}"


def compare_crossover(
    ledger_a: pd.DataFrame,
    ledger_b: pd.DataFrame,
    policy: str = DEFAULT_POLICY,
    reference: str = DEFAULT_REFERENCE,
    z: float = DEFAULT_Z,
) -> CrossoverComparison:
    """Crossover of each ledger and b - a (None when either never crossed)."""
    a = crossover(regret_curves(ledger_a), policy, reference, z)
    b = crossover(regret_curves(ledger_b), policy, reference, z)
    diff = None if a.event is None or b.event is None else b.event - a.event
    return CrossoverComparison(a, b, diff)


# --------------------------------------------------------------------------- single runs


def poor_choices(
    ledger: pd.DataFrame, run: int | None = None, policy: str | None = None
) -> pd.DataFrame:
    """Events of one run (default: the first) where the chosen actor was asleep/off duty."""
    if run is None:
        run = int(ledger[RUN].iloc[0])
    mask = (ledger[RUN] == run) & ledger[ASLEEP].astype(bool)
    if policy is not None:
        mask &= ledger[POLICY].astype(str) == policy
    wanted = [RUN, POLICY, EVENT, HOURS, ACTOR, LOCATION, REGRET, CUM_REGRET]
    return ledger.loc[mask, [c for c in wanted if c in ledger.columns]].reset_index(drop=True)
