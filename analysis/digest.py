"""A study reduced to what its statistics and figures need, in bounded memory.

Every number ``analyze`` reports and every study figure comes from three things: the
per-run table (``stats.per_run``), the regret curves over runs (``stats.regret_curves``)
and the rows of one run (the single-run figure). None needs the whole ledger at once, so
a ledger is read a group of whole runs at a time (``read_digest``) and memory stays at
one group however many runs the study has; a study still in memory is cut into the same
groups (``digest_frame``), so both give the same numbers to the last bit.

The outcome figures (reward, cost, wake share and who is asked, over mission time)
need sums per (policy, run, time bin) and per (policy, time bin, actor): small tables
(policies x runs x ``TIME_BINS``) summed group by group, in the same pass.

Curves of several groups are combined with the pairwise update of Chan, Golub and
LeVeque (1983) for means and sums of squared deviations; a study that fits in one
group (up to ``GROUP_ROWS`` rows) gets exactly ``regret_curves`` of its ledger.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from analysis.runs import from_kept_runs
from analysis.stats import event_moments, per_run, regret_curves
from ledger.checked import read_checked_chunks
from ledger.contract import (
    ACTOR,
    ASLEEP,
    CELL,
    COST,
    CUM_REGRET,
    DELAY_HOURS,
    END_HOURS,
    EVENT,
    HELP_HOURS,
    HOURS,
    POLICY,
    REGRET,
    REQUEST_HOURS,
    REWARD,
    RUN,
    RUNS_COLUMNS,
    RUNS_FILE,
    RUNS_KEPT_COLUMNS,
    WAIT_HOURS,
    runs_only,
)
from ledger.read import DIGEST_COLUMNS, read_sweep_index, tidy, unify_categories
from ledger.rules import LedgerError

#: rows of whole runs analysed at a time (about 90 MB of analysis columns)
GROUP_ROWS = 2_000_000
_CHUNK_ROWS = 500_000  # rows parsed per read_csv chunk
#: about this many time bins over a run for the outcome figures
TIME_BINS = 40
# bin widths a reader can count in (hours)
_NICE_HOURS = (0.25, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 12.0, 24.0, 48.0, 96.0, 168.0)


@dataclass(frozen=True)
class StudyDigest:
    """What the statistics and figures of one study need.

    ``runs``: ``per_run`` of the ledger; ``curves``: ``regret_curves`` of it (combined
    over groups of runs); ``first_run``: the ledger rows of its first run.
    """

    runs: pd.DataFrame
    curves: pd.DataFrame
    first_run: pd.DataFrame
    #: per (policy, run, bin): requests and sums of reward, cost, asleep, regret
    bins: pd.DataFrame | None = None
    #: per (policy, bin, actor): requests, over all runs
    actors: pd.DataFrame | None = None
    #: per (policy, run, actor): requests (the Earth share per run)
    actor_runs: pd.DataFrame | None = None
    #: task mode, per (policy, run): events and sums of idle, wait, help, delay hours
    tasks: pd.DataFrame | None = None
    #: width of a time bin (hours); bin b covers [b * width, (b + 1) * width)
    bin_hours: float = float("nan")
    #: ``output.keep: runs``: ``runs`` only, read from runs.csv; the per-event tables
    #: (``curves``, ``first_run``) are empty and the outcome tables None
    runs_only: bool = False


def bin_width(hours: float, bins: int = TIME_BINS) -> float:
    """The first width in ``_NICE_HOURS`` giving at most ``bins`` bins over ``hours``."""
    for width in _NICE_HOURS:
        if hours / width <= bins:
            return width
    return float(2 ** math.ceil(math.log2(hours / bins)))


def _codes(column: pd.Series) -> tuple[np.ndarray, list[str]]:
    """Integer codes (of the narrowest type) and their labels of a category (or any)
    column."""
    if isinstance(column.dtype, pd.CategoricalDtype):
        return column.array.codes, [str(c) for c in column.cat.categories]
    labels, codes = np.unique(column.astype(str).to_numpy(), return_inverse=True)
    return codes.astype(np.int64), [str(c) for c in labels]


def _count_by(key: np.ndarray, shape: tuple[int, ...], sums: dict[str, np.ndarray]) -> tuple:
    """Rows and weighted sums per cell of ``shape`` (``key``: each row's flat cell index,
    C order): one ``np.bincount`` per sum instead of a pandas group-by (several times
    faster here)."""
    total = math.prod(shape)
    n = np.bincount(key, minlength=total).reshape(shape)
    return n, {k: np.bincount(key, weights=v, minlength=total) for k, v in sums.items()}


def _present(n: np.ndarray, sums: dict[str, np.ndarray]) -> tuple:
    """The cells of ``n`` that have rows, in the order of their flat index: their
    indices along each axis, their rows and their ``sums``."""
    present = np.flatnonzero(n)
    parts = np.unravel_index(present, n.shape)
    return parts, n.reshape(-1)[present], {k: v.reshape(-1)[present] for k, v in sums.items()}


@dataclass(frozen=True)
class _Keys:
    """A group's rows as integers: policy and actor codes (``actor`` None without the
    column), run numbers from ``first``, and the numbers of each."""

    policy: np.ndarray
    policies: int
    run: np.ndarray
    first: int
    runs: int
    actor: np.ndarray | None
    actors: int


def _counts(keys: _Keys, hours: np.ndarray, width: float, sums: dict) -> tuple:
    """Rows and ``sums`` per (policy, run, bin), rows per (policy, bin, actor) and per
    (policy, run, actor), as dense arrays (the last two None without an actor column),
    by ``np.bincount``, one call per table and sum."""
    binned = (hours // width).astype(np.int64)
    bins = int(binned.max()) + 1
    # flat cell indices built once and extended: (policy, run), then (policy, run, bin)
    by_run = keys.policy.astype(np.int64) * keys.runs + keys.run - keys.first
    n, totals = _count_by(by_run * bins + binned, (keys.policies, keys.runs, bins), sums)
    if keys.actor is None:
        return n, totals, None, None
    actor, actors = keys.actor.astype(np.int64), keys.actors
    key = (keys.policy.astype(np.int64) * bins + binned) * actors + actor
    actor_n, _ = _count_by(key, (keys.policies, bins, actors), {})
    run_n, _ = _count_by(by_run * actors + actor, (keys.policies, keys.runs, actors), {})
    return n, totals, actor_n, run_n


def _outcomes(group: pd.DataFrame, width: float) -> dict[str, pd.DataFrame]:
    """One group's sums per (policy, run, bin), (policy, bin, actor), (policy, run, actor)."""
    out: dict[str, pd.DataFrame] = {}
    if HOURS not in group.columns:
        return out
    policy, policies = _codes(group[POLICY])
    actor, actors = _codes(group[ACTOR]) if ACTOR in group.columns else (None, [])
    run = group[RUN].to_numpy()
    first = int(run.min())
    keys = _Keys(policy, len(policies), run, first, int(run.max()) - first + 1, actor, len(actors))
    sums = {c: group[c].to_numpy(dtype=float) for c in (REWARD, COST, ASLEEP, REGRET) if c in group}
    hours = group[HOURS].to_numpy()
    n, totals, actor_n, run_n = _counts(keys, hours, width, sums)
    names = np.array(policies, dtype=object)
    (p, r, b), n, totals = _present(n, totals)
    out["bins"] = pd.DataFrame(
        {POLICY: names[p], RUN: (r + first).astype(np.int32), "bin": b.astype(np.int32), "n": n}
        | totals
    )
    if actor is not None:
        who = np.array(actors, dtype=object)
        (p, b, a), n, _ = _present(actor_n, {})
        out["actors"] = pd.DataFrame(
            {POLICY: names[p], "bin": b.astype(np.int32), ACTOR: who[a], "n": n}
        )
        (p, r, a), n, _ = _present(run_n, {})
        out["actor_runs"] = pd.DataFrame(
            {POLICY: names[p], RUN: (r + first).astype(np.int32), ACTOR: who[a], "n": n}
        )
    if END_HOURS in group.columns and REQUEST_HOURS in group.columns:
        task = {"idle_hours": group[END_HOURS].to_numpy() - group[REQUEST_HOURS].to_numpy()}
        for c in (WAIT_HOURS, HELP_HOURS, DELAY_HOURS):
            if c in group.columns:
                task[c] = group[c].to_numpy(dtype=float)
        by_run = policy.astype(np.int64) * keys.runs + run - first
        n, totals = _count_by(by_run, (len(policies), keys.runs), task)
        (p, r), n, totals = _present(n, totals)
        out["tasks"] = pd.DataFrame(
            {POLICY: names[p], RUN: (r + first).astype(np.int32), "events": n} | totals
        )
    return out


def _join_outcomes(parts: list[dict[str, pd.DataFrame]], order: list[str]) -> dict:
    """The groups' tables as one each; bins and actors of different groups are summed."""
    joined: dict = {}
    for name in ("bins", "actors", "actor_runs", "tasks"):
        tables = [p[name] for p in parts if name in p]
        if not tables:
            continue
        for t in tables:
            for c in (POLICY, ACTOR):
                if c in t.columns:
                    t[c] = t[c].astype(str)
        table = pd.concat(tables, ignore_index=True) if len(tables) > 1 else tables[0]
        if name == "actors" and len(tables) > 1:
            # runs are whole in a group, but a (policy, bin, actor) spans groups
            table = table.groupby([POLICY, "bin", ACTOR], sort=False).sum().reset_index()
        table[POLICY] = pd.Categorical(table[POLICY], categories=order)
        keys = [c for c in (POLICY, RUN, "bin", ACTOR) if c in table.columns]
        joined[name] = table.sort_values(keys, kind="stable").reset_index(drop=True)
    return joined


def digest_groups(groups: Iterable[pd.DataFrame]) -> StudyDigest:
    """Digest a ledger given as consecutive groups of whole runs (in ledger order)."""
    tables, moments, first_run = [], None, None
    outcomes: list[dict[str, pd.DataFrame]] = []
    width = math.nan
    # the first group is held until a second one comes: a study of one group gets
    # regret_curves itself, and its moments are never computed
    first_group = None
    order: list[str] = []
    for group in groups:
        if not len(group):
            continue
        if first_run is None:
            first = group[RUN].iloc[0]
            first_run = group[group[RUN] == first].reset_index(drop=True)
            first_group = group
            if HOURS in group.columns:
                width = bin_width(float(np.nanmax(group[HOURS].to_numpy())) or 1.0)
        else:
            if moments is None:
                moments, first_group = _moments(first_group), None
            moments = _combine(moments, _moments(group))
        tables.append(per_run(group))
        # per_run's policies are a category in the group's order of appearance
        order += [p for p in tables[-1][POLICY].cat.categories if p not in order]
        if not math.isnan(width):
            outcomes.append(_outcomes(group, width))
    if first_run is None:
        raise ValueError("the ledger has no rows")
    runs = pd.concat(tables, ignore_index=True) if len(tables) > 1 else tables[0]
    runs[POLICY] = pd.Categorical(runs[POLICY].astype(str), categories=order)
    runs = runs.sort_values([POLICY, RUN], kind="stable").reset_index(drop=True)
    curves = regret_curves(first_group) if moments is None else _curves(moments, order)
    return StudyDigest(runs, curves, first_run, **_join_outcomes(outcomes, order), bin_hours=width)


def _moments(group: pd.DataFrame) -> pd.DataFrame:
    """Per (policy, event): count, mean and sum of squared deviations of one group."""
    out = event_moments(group, "var")
    out[POLICY] = out[POLICY].astype(str)
    n = out["n"].to_numpy(dtype=float)
    for name, column in (("cum", CUM_REGRET), ("reg", REGRET)):
        var = out.pop(f"{column}_var").to_numpy()
        out[f"{name}_mean"] = out.pop(f"{column}_mean")
        out[f"{name}_m2"] = np.where(n > 1, var * (n - 1), 0.0)
    return out.set_index([POLICY, EVENT])


def _combine(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """Moments of two groups together (Chan et al.'s pairwise update)."""
    index = a.index.union(b.index, sort=False)
    a, b = a.reindex(index), b.reindex(index)
    na = a["n"].fillna(0).to_numpy(dtype=float)
    nb = b["n"].fillna(0).to_numpy(dtype=float)
    n = na + nb
    out = pd.DataFrame(index=index)
    out["n"] = n.astype(np.int64)
    for name in ("cum", "reg"):
        ma, mb = a[f"{name}_mean"].to_numpy(), b[f"{name}_mean"].to_numpy()
        qa, qb = a[f"{name}_m2"].to_numpy(), b[f"{name}_m2"].to_numpy()
        only_a, only_b = nb == 0, na == 0
        delta = mb - ma
        mean = ma + delta * (nb / np.where(n > 0, n, 1))
        m2 = qa + qb + delta * delta * (na * nb / np.where(n > 0, n, 1))
        out[f"{name}_mean"] = np.where(only_a, ma, np.where(only_b, mb, mean))
        out[f"{name}_m2"] = np.where(only_a, qa, np.where(only_b, qb, m2))
    if "hours_mean" in a.columns:
        ha, hb = a["hours_mean"].to_numpy(), b["hours_mean"].to_numpy()
        weighted = (np.nan_to_num(ha) * na + np.nan_to_num(hb) * nb) / np.where(n > 0, n, 1)
        out["hours_mean"] = np.where(nb == 0, ha, np.where(na == 0, hb, weighted))
    return out


def _curves(moments: pd.DataFrame, order: list[str]) -> pd.DataFrame:
    """``regret_curves``' columns from combined moments."""
    out = moments.reset_index()
    out[POLICY] = pd.Categorical(out[POLICY], categories=order)
    out = out.sort_values([POLICY, EVENT], kind="stable").reset_index(drop=True)
    n = out["n"].to_numpy(dtype=float)
    root_n = np.sqrt(n)
    with np.errstate(invalid="ignore", divide="ignore"):
        for name, column in (("cum", CUM_REGRET), ("reg", REGRET)):
            sd = np.where(n > 1, np.sqrt(out.pop(f"{name}_m2").to_numpy() / (n - 1)), np.nan)
            out[f"{column}_mean"] = out.pop(f"{name}_mean")
            out[f"{column}_se"] = sd / root_n
    first = [POLICY, EVENT, "n", "cum_regret_mean", "cum_regret_se", "regret_mean", "regret_se"]
    return out[first + [c for c in out.columns if c not in first]]


# --------------------------------------------------------------------------- groups


def _group_boundaries(run: np.ndarray) -> np.ndarray:
    """Row positions where a new run starts (the ledger holds each run's rows together)."""
    return np.flatnonzero(np.r_[True, run[1:] != run[:-1]])


def _runs_per_group(rows_of_first_run: int) -> int:
    return max(1, GROUP_ROWS // max(rows_of_first_run, 1))


def frame_groups(ledger: pd.DataFrame) -> Iterator[pd.DataFrame]:
    """A ledger in memory as the groups of whole runs ``read_digest`` would read."""
    starts = _group_boundaries(ledger[RUN].to_numpy())
    ends = np.r_[starts[1:], len(ledger)]
    size = _runs_per_group(int(ends[0] - starts[0])) if len(starts) else 1
    for i in range(0, len(starts), size):
        group = ledger.iloc[starts[i] : ends[min(i + size, len(starts)) - 1]]
        yield tidy(group.reset_index(drop=True))


def digest_frame(ledger: pd.DataFrame) -> StudyDigest:
    """Digest of a ledger already in memory (same groups, same numbers as ``read_digest``)."""
    return digest_groups(frame_groups(ledger))


def file_groups(
    path: str | Path, columns: Iterable[str] = DIGEST_COLUMNS
) -> Iterator[pd.DataFrame]:
    """A ledger file as consecutive groups of whole runs, parsed a chunk at a time.

    The ledger is checked on the way (``ledger.checked.read_checked_chunks``): a
    ledger that is not what docs/ledger.md says raises ``LedgerError`` instead of
    giving numbers.
    """
    pending: list[pd.DataFrame] = []
    starts: list[int] = []  # rows (counted from the first pending row) where runs begin
    held = 0  # rows pending
    last_run = None
    size = None
    for chunk in read_checked_chunks(path, columns, _CHUNK_ROWS):
        run = chunk[RUN].to_numpy()
        begins = _group_boundaries(run)
        if last_run is not None and run[0] == last_run:
            begins = begins[1:]  # the previous chunk's last run goes on
        starts += (begins + held).tolist()
        held += len(chunk)
        last_run = run[-1]
        pending.append(chunk)
        if size is None and len(starts) > 1:
            size = _runs_per_group(starts[1] - starts[0])
        # the last run may go on in the next chunk: only the groups before it are whole
        if size is None or len(starts) - 1 < size:
            continue
        frame = _join(pending)
        while len(starts) - 1 >= size:
            cut = starts[size]
            yield tidy(frame.iloc[:cut].reset_index(drop=True))
            frame = frame.iloc[cut:]
            starts = [s - cut for s in starts[size:]]
            held -= cut
        pending = [frame.reset_index(drop=True)]
    if held:
        yield tidy(_join(pending).reset_index(drop=True))


def _join(frames: list[pd.DataFrame]) -> pd.DataFrame:
    # one set of categories first, or concat would fall back to strings
    return frames[0] if len(frames) == 1 else pd.concat(unify_categories(frames), ignore_index=True)


def read_digest(path: str | Path) -> StudyDigest:
    """Digest of a study's ledger file, read in groups of whole runs (a folder that
    kept runs only: ``read_runs_digest``)."""
    if runs_only(Path(path)):
        return read_runs_digest(Path(path))
    return digest_groups(file_groups(path))


def read_runs_digest(folder: Path) -> StudyDigest:
    """The digest of a folder that kept runs only (``output.keep: runs``): its runs.csv,
    checked against the folder's record first (``LedgerError`` naming the file that
    differs), as ``per_run`` gives it from a ledger."""
    from ledger.checked import verify_record

    path = Path(folder) / RUNS_FILE
    verify_record(Path(folder))
    expected = [*RUNS_COLUMNS, *RUNS_KEPT_COLUMNS]
    try:
        table = pd.read_csv(path)
    except (ValueError, UnicodeDecodeError) as exc:
        raise LedgerError(path, None, f"not a readable runs table ({exc})") from None
    if list(table.columns) != expected:
        raise LedgerError(
            path, 1, f"columns {list(table.columns)} (expected {', '.join(expected)})"
        )
    if not len(table):
        raise LedgerError(path, None, "holds no runs")
    empty = pd.DataFrame()
    return StudyDigest(from_kept_runs(table), empty, empty, runs_only=True)


def cell_digests(path: str | Path) -> Iterator[tuple[dict, StudyDigest]]:
    """(cell row of sweep.csv, digest of its ledger), one cell at a time."""
    path = Path(path)
    for row in read_sweep_index(path).to_dict("records"):
        yield row, read_digest(path / str(row[CELL]))
