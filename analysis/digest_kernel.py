"""The study digest's group-by sums compiled with Numba, bit for bit pandas' and numpy's.

Why compiled: a study's digest (:mod:`analysis.digest`) makes a dozen pandas group-bys
and ``np.bincount`` calls over millions of ledger rows, each its own pass with its own
factorize of the keys; here one pass over the rows does all the sums of a table, with
the keys read as small dense integers (a category's code, a run or an event number).

Why the bits are the same: each sum is made with the operations pandas 3 makes in
``pandas/_libs/groupby.pyx``, in the same order (the rows in ledger order, each added
to its group's accumulators):

- ``group_sum`` and ``group_mean``: Kahan's compensated sum, ``y = v - c``,
  ``t = s + y``, ``c = t - s - y``, ``s = t``; mean = s / count;
- ``group_var``: Welford's update, ``mean += (v - old) / n``,
  ``m2 += (v - mean) * (v - old)``; var = m2 / (n - 1), std = sqrt(var), NaN for n <= 1;
- ``np.bincount(key, weights)``: a plain ``+=`` into the key's cell, from 0.0.

pandas skips NaN and resets a compensation that is not a number (infinities): the
kernels do not copy that, they give up (return False) on a value that is not finite or
a sum that overflows, and the caller then runs the pandas or numpy code itself. LLVM
reassociates no floating-point sum without ``fastmath``, which these kernels leave off.
tests/test_digest_kernel.py checks the bits against the pandas code.

Numba is optional: importing this module fails where it is not installed, and the
digest runs its pandas code. The kernels are used only where Numba runs already (a
study's main process, for the simulator's kernels): starting it for them alone would
cost more than they save below ~7 million rows (:func:`analysis.runs.compiled_kernels`).
"""

from __future__ import annotations

import math

import numba  # noqa: F401 - the module fails to import, as documented, without Numba
import numpy as np

from policies import compiled

#: division by zero gives inf or nan as in numpy instead of raising
jit = compiled.jit(error_model="numpy")

#: a partial sum past this is treated as an overflow (the caller falls back)
_LIMIT = 1e300


@jit
def _cells(codes, lut, key, low, width, out):
    for i in range(codes.shape[0]):
        c = codes[i]
        if c < 0 or c >= lut.shape[0]:
            return False
        k = key[i] - low
        if k < 0 or k >= width:
            return False
        out[i] = lut[c] * width + k
    return True


@jit
def _first_seen(codes, categories, out):
    seen = np.zeros(categories, dtype=np.bool_)
    found = 0
    for i in range(codes.shape[0]):
        c = codes[i]
        if c < 0 or c >= categories:
            return -1
        if not seen[c]:
            seen[c] = True
            out[found] = c
            found += 1
            if found == categories:
                break
    return found


@jit
def _kahan_add(s, c, cell, v):
    """``group_sum``'s step for one value into ``s[cell]`` (compensation ``c[cell]``)."""
    y = v - c[cell]
    t = s[cell] + y
    c[cell] = t - s[cell] - y
    s[cell] = t
    return abs(t) < _LIMIT


@jit
def _run_table(cell, event, regret, reward, asleep, out_n, out_sums, out_asleep, last):
    comp = np.zeros_like(out_sums)
    best = np.zeros(out_n.shape[0], dtype=np.int64)
    has_reward = reward.shape[0] > 0
    has_asleep = asleep.shape[0] > 0
    for i in range(cell.shape[0]):
        g = cell[i]
        v = regret[i]
        if not (abs(v) < _LIMIT and _kahan_add(out_sums[0], comp[0], g, v)):
            return False
        if has_reward:
            v = reward[i]
            if not (abs(v) < _LIMIT and _kahan_add(out_sums[1], comp[1], g, v)):
                return False
        if has_asleep and asleep[i]:
            out_asleep[g] += 1
        e = event[i]
        # group_idxmin_idxmax: the first row of the largest event
        if out_n[g] == 0 or e > best[g]:
            best[g] = e
            last[g] = i
        out_n[g] += 1
    return True


@jit
def _event_table(cell, cum, regret, hours, out_n, out_mean, out_var):
    cells = out_n.shape[0]
    sums = np.zeros((3, cells))
    comp = np.zeros((3, cells))
    wmean = np.zeros((2, cells))
    m2 = np.zeros((2, cells))
    has_hours = hours.shape[0] > 0
    for i in range(cell.shape[0]):
        g = cell[i]
        n = out_n[g] + 1
        out_n[g] = n
        for j in range(2):
            v = cum[i] if j == 0 else regret[i]
            if not (abs(v) < _LIMIT and _kahan_add(sums[j], comp[j], g, v)):
                return False
            # group_var keeps its own mean, apart from group_mean's sum
            old = wmean[j, g]
            wmean[j, g] += (v - old) / n
            m2[j, g] += (v - wmean[j, g]) * (v - old)
            if not abs(m2[j, g]) < _LIMIT:
                return False
        if has_hours:
            v = hours[i]
            if not (abs(v) < _LIMIT and _kahan_add(sums[2], comp[2], g, v)):
                return False
    # as group_mean and group_var finish: sum / count, m2 / (count - ddof)
    for g in range(cells):
        n = out_n[g]
        for j in range(3):
            out_mean[j, g] = sums[j, g] / n if n > 0 else math.nan
        for j in range(2):
            out_var[j, g] = m2[j, g] / (n - 1.0) if n > 1 else math.nan
    return True


@jit
def _time_bins(hours, width, out):
    top = -1
    for i in range(hours.shape[0]):
        # numpy's float // is CPython's float floor division (fmod, then snap to the
        # nearest integer), the algorithm Numba compiles for //
        b = hours[i] // width
        if not (b >= 0.0 and b < 2147483647.0):  # an int32 bin, as out holds
            return -1
        k = int(b)
        out[i] = k
        if k > top:
            top = k
    return top


@jit
def _outcome_table(policy, run, first, binned, actor, weights, bin_n, bin_sums, actor_n, run_n):
    actors = actor_n.shape[2]
    has_actor = actor.shape[0] > 0
    for i in range(policy.shape[0]):
        p = policy[i]
        if p < 0:
            return False
        r = run[i] - first
        b = binned[i]
        bin_n[p, r, b] += 1
        for k in range(len(weights)):
            bin_sums[k, p, r, b] += weights[k][i]
        if has_actor:
            a = actor[i]
            if a < 0 or a >= actors:
                return False
            actor_n[p, b, a] += 1
            run_n[p, r, a] += 1
    return True


def _frozen(values: np.ndarray) -> np.ndarray:
    """A read-only view: pandas hands out read-only columns, and an array's
    writeability is part of a compiled function's type, so inputs read only compile
    (and are warmed up) once."""
    view = values.view()
    view.flags.writeable = False
    return view


def first_seen(codes: np.ndarray, categories: int) -> np.ndarray | None:
    """The codes in order of first appearance (``pd.unique`` of a category column);
    None where a code is missing (-1). The scan stops once every category is seen."""
    out = np.empty(categories, dtype=np.int64)
    found = _first_seen(_frozen(codes), categories, out)
    return None if found < 0 else out[:found]


def cells(codes, lut, key, low: int, width: int, out: np.ndarray) -> bool:
    """Each row's dense cell ``lut[code] * width + key - low`` into ``out``; False where
    a code has no place (a missing category, -1) or a key is outside ``[low, low + width)``."""
    return _cells(_frozen(codes), _frozen(lut), _frozen(key), low, width, out)


def run_table(cell, event, regret, reward, asleep, n, sums, asleep_n, last) -> bool:
    """``per_run``'s sums per (policy, run) cell: rows (``n``), Kahan sums of regret and
    reward (``sums[0]``, ``[1]``), asleep rows (``asleep_n``) and the position of each
    cell's first row with its largest event (``idxmax``'s choice, ``last``). ``reward``
    and ``asleep`` may be empty (a ledger without the column). False where a value is
    not finite or a sum overflows."""
    inputs = map(_frozen, (cell, event, regret, reward, asleep))
    return _run_table(*inputs, n, sums, asleep_n, last)


def event_table(cell, cum, regret, hours, n, means, spreads) -> bool:
    """``event_moments``' per (policy, event) cell: rows (``n``), means of cum_regret,
    regret and hours (``means[0..2]``; ``hours`` may be empty) and variances of
    cum_regret and regret (``spreads[0..1]``). False where a value is not finite or a
    sum overflows."""
    inputs = map(_frozen, (cell, cum, regret, hours))
    return _event_table(*inputs, n, means, spreads)


def time_bins(hours: np.ndarray, width: float, out: np.ndarray) -> int:
    """``(hours // width).astype(np.int64)`` into ``out`` (int32); the largest bin, or -1
    where an hour is not a number or its bin is negative or past 2**31 - 2."""
    return _time_bins(_frozen(hours), width, out)


def outcome_table(policy, run, first, binned, actor, weights, n, sums, actor_n, run_n) -> bool:
    """``np.bincount``'s rows (``n``) and sums of each of ``weights`` (``sums``) per
    (policy, run, bin) cell, and rows per (policy, bin, actor) (``actor_n``) and
    (policy, run, actor) (``run_n``; ``actor`` may be empty), in one pass. False where a
    code is missing (-1)."""
    inputs = map(_frozen, (policy, run, binned, actor))
    policy, run, binned, actor = inputs
    weights = tuple(map(_frozen, weights))
    return _outcome_table(policy, run, first, binned, actor, weights, n, sums, actor_n, run_n)


def warm_up() -> None:
    """Load (or compile) every kernel now, with the argument types the digest uses."""
    kernels = (
        _first_seen,
        _cells,
        _kahan_add,
        _run_table,
        _event_table,
        _time_bins,
        _outcome_table,
    )
    compiled.warm_up(kernels, _tiny_calls)


def _tiny_calls() -> None:
    cell = np.zeros(1, dtype=np.int32)
    lut = np.zeros(1, dtype=np.int64)
    # the ledger's types (analysis.contract.INT_DTYPES); others compile on first use
    key, code = np.zeros(1, dtype=np.int32), np.zeros(1, dtype=np.int8)
    first_seen(code, 1)
    cells(code, lut, key, 0, 1, cell)
    one, none = np.zeros(1), np.zeros(0)
    n = np.zeros(1, dtype=np.int64)
    for reward, asleep in ((one, np.zeros(1, dtype=np.bool_)), (none, np.zeros(0, np.bool_))):
        run_table(cell, key, one, reward, asleep, n, np.zeros((2, 1)), n.copy(), n.copy())
    for hours in (one, none):
        event_table(cell, one, one, hours, n, np.zeros((3, 1)), np.zeros((2, 1)))
    binned = key.copy()
    time_bins(one, 1.0, binned)
    counts = np.zeros((1, 1, 1), dtype=np.int64)
    sums = np.zeros((4, 1, 1, 1))
    outcome_table(
        code, key, 0, binned, code, (one,) * 4, counts, sums, counts.copy(), counts.copy()
    )
