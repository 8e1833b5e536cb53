"""The rules a ledger's rows keep, whatever its format (docs/ledger.md "What analyze
checks"): the order of runs, policies and events, and the values no ledger holds.

``ledger.checked`` applies them to a CSV ledger a chunk of lines at a time,
``ledger.checked_parquet`` to a Parquet ledger a row group at a time.
"""

from __future__ import annotations

import contextlib
import csv
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ledger.contract import (
    ASLEEP,
    CUM_REGRET,
    EVENT,
    FAILED_RUNS_FILE,
    HOURS,
    LEDGER_RECORD_FILE,
    POLICY,
    REGRET,
    RESOLVED_SCENARIO_FILE,
    REWARD,
    RUN,
)

FINITE_COLUMNS = (REGRET, REWARD, CUM_REGRET, HOURS)
_BOOL_TEXT = frozenset({"true", "false", "1", "0", "1.0", "0.0", "yes", "no"})


class LedgerError(ValueError):
    """A ledger that ``analyze`` refuses: ``path:line: message`` (line 1-based)."""

    def __init__(self, path: Path, line: int | None, message: str) -> None:
        self.path, self.line, self.message = Path(path), line, message
        where = f"{path}:{line}" if line is not None else str(path)
        super().__init__(f"{where}: {message}")


@dataclass(frozen=True)
class Expected:
    """What a study folder says its ledger holds (None: not known, not checked)."""

    runs: int | None = None
    policies: tuple[str, ...] | None = None
    tasks: bool | None = None
    failed: frozenset[int] = frozenset()  # runs listed in failed_runs.csv


def expected_of(folder: str | Path) -> Expected:
    """The runs, policy labels and mode of ``folder/scenario.resolved.yaml`` and the
    failed runs of ``folder/failed_runs.csv``; whatever is missing is not checked.

    Only the YAML is read (no validation): an analyst's folder of CSVs without a
    scenario file still analyses, with the checks that need no scenario.
    """
    import yaml

    folder = Path(folder)
    try:
        data = yaml.safe_load((folder / RESOLVED_SCENARIO_FILE).read_text())
    except (OSError, UnicodeDecodeError, yaml.YAMLError):
        data = None
    data = data if isinstance(data, dict) else {}
    runs = data.get("runs")
    runs = runs if isinstance(runs, int) and not isinstance(runs, bool) and runs >= 0 else None
    runs = _stopped_at(folder, runs)
    policies = None
    listed = data.get("policies")
    if isinstance(listed, list) and listed and all(isinstance(p, dict) for p in listed):
        labels = [p.get("label") or p.get("name") for p in listed]
        if all(isinstance(label, str) for label in labels):
            policies = tuple(dict.fromkeys(labels))
    failures = data.get("failures")
    mode = failures.get("mode") if isinstance(failures, dict) else None
    tasks = None if mode is None else mode == "tasks"
    failed: set[int] = set()
    try:
        with open(folder / FAILED_RUNS_FILE, newline="") as fh:
            for row in csv.DictReader(fh):
                with contextlib.suppress(TypeError, ValueError):
                    failed.add(int(row.get(RUN) or ""))
    except (OSError, UnicodeDecodeError, csv.Error):
        pass
    return Expected(runs, policies, tasks, frozenset(failed))


def _stopped_at(folder: Path, runs: int | None) -> int | None:
    """The runs a ledger that ``stop:`` ended early holds (its record says so: the first
    ``runs`` of the ``asked``), else ``runs``."""
    import json

    try:
        record = json.loads((folder / LEDGER_RECORD_FILE).read_text())
    except (OSError, ValueError, UnicodeDecodeError):
        return runs
    if not isinstance(record, dict) or not record.get("stopped") or record.get("asked") != runs:
        return runs
    held = record.get("runs")
    return held if isinstance(held, int) and not isinstance(held, bool) and held >= 0 else runs


class Structure:
    """The order of a ledger's rows (docs/ledger.md), checked a chunk at a time.

    Rows come by run (increasing), then policy (in the scenario's order), then event
    0, 1, 2, ...; in study mode every (run, policy) has the same number of events
    (the policies share the world), in task mode each policy's count is its own and
    a policy may have no rows in a run.
    """

    def __init__(self, path: Path, expected: Expected, tasks: bool) -> None:
        self.path, self.expected, self.tasks = path, expected, tasks
        self.known = expected.policies is not None
        self.labels: list[str] = list(expected.policies or ())  # by id
        self.ids = {label: i for i, label in enumerate(self.labels)}
        # the scenario's order of policies; without a scenario, the first run's
        self.order: list[int] = list(range(len(self.labels)))
        self.position = {i: i for i in self.order}
        self.first_run: int | None = None
        self.run = self.pos = -1  # the open (run, policy) block
        self.event = -1
        self.length = 0  # rows of the open block so far
        self.start = 0  # its first line
        self.rows_per_block: int | None = None  # study mode: the first block's

    def ids_of(self, policy: pd.Series) -> np.ndarray:
        """Each row's policy id (ids are the same from chunk to chunk)."""
        mapping = np.empty(len(policy.cat.categories), dtype=np.int64)
        for i, label in enumerate(map(str, policy.cat.categories)):
            if label not in self.ids:
                self.ids[label] = len(self.labels)
                self.labels.append(label)
            mapping[i] = self.ids[label]
        return mapping[policy.cat.codes.to_numpy()]

    def check(self, run: np.ndarray, pid: np.ndarray, event: np.ndarray, row0: int) -> None:
        """Check one chunk's rows (the ``row0``-th row of the ledger first)."""
        n = len(run)
        change = np.empty(n, dtype=bool)
        change[0] = run[0] != self.run or self.pos < 0 or pid[0] != self.order[self.pos]
        np.not_equal(run[1:], run[:-1], out=change[1:])
        change[1:] |= pid[1:] != pid[:-1]
        previous = np.empty(n, dtype=np.int64)
        previous[0] = self.event
        previous[1:] = event[:-1]
        wanted = np.where(change, 0, previous + 1)
        wrong = np.flatnonzero(event != wanted)
        stop = int(wrong[0]) if len(wrong) else n
        done = 0
        for s in np.flatnonzero(change[: stop + 1]).tolist():
            self.length += s - done
            done = s
            self._next_block(int(run[s]), int(pid[s]), row0 + s + 2)
        if stop < n:
            got, want = int(event[stop]), int(wanted[stop])
            raise LedgerError(
                self.path,
                row0 + stop + 2,
                f"event {got} of run {int(run[stop])}, policy {self.labels[int(pid[stop])]}: "
                f"expected event {want} (events of a run and policy are 0, 1, 2, ... in "
                "order: rows lost or repeated?)",
            )
        self.length += n - done
        self.event = int(event[-1])

    def _name(self, pos: int) -> str:
        return self.labels[self.order[pos]]

    def _position(self, pid: int, run: int, line: int) -> int:
        if pid in self.position:
            return self.position[pid]
        label = self.labels[pid]
        if not self.known and (self.first_run is None or run == self.first_run):
            self.position[pid] = len(self.order)
            self.order.append(pid)
            return self.position[pid]
        known = [self.labels[i] for i in self.order]
        where = "the scenario's policies" if self.known else "the first run's policies"
        raise LedgerError(
            self.path, line, f"policy {label!r} is not one of {where} ({', '.join(known)})"
        )

    def _next_block(self, run: int, pid: int, line: int) -> None:
        """A (run, policy) block starts at ``line``: close the open one, check the step."""
        if self.pos >= 0:
            self._close_block()
        if run < 0 or (self.expected.runs is not None and run >= self.expected.runs):
            runs = self.expected.runs
            known = f" ({RESOLVED_SCENARIO_FILE} has runs: {runs})" if runs is not None else ""
            raise LedgerError(self.path, line, f"run {run} is not a run of this study{known}")
        pos = self._position(pid, run, line)
        if self.pos < 0:
            failed = self.expected.failed
            first = next(r for r in range(len(failed) + 1) if r not in failed)
            self._missing(line, range(first, run), f"the ledger starts with run {run}")
            self.first_run = run
            if not self.tasks and pos != 0:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(0)}"
                )
        elif run == self.run:
            if pos <= self.pos:
                raise LedgerError(
                    self.path,
                    line,
                    f"run {run}: policy {self._name(pos)} after {self._name(self.pos)} (the "
                    f"policies come in the order {', '.join(map(self._name, range(len(self.order))))}"
                    ": rows repeated?)",
                )
            if not self.tasks and pos != self.pos + 1:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(self.pos + 1)}"
                )
        elif run < self.run:
            raise LedgerError(
                self.path,
                line,
                f"run {run} after run {self.run} (runs come in increasing order: rows repeated?)",
            )
        else:
            self._end_run(line)
            self._missing(line, range(self.run + 1, run), f"run {run} follows run {self.run}")
            if not self.tasks and pos != 0:
                raise LedgerError(
                    self.path, line, f"run {run} has no rows of policy {self._name(0)}"
                )
        self.run, self.pos, self.length, self.event, self.start = run, pos, 0, -1, line

    def _close_block(self) -> None:
        if self.tasks:
            return
        if self.rows_per_block is None:
            self.rows_per_block = self.length
        elif self.length != self.rows_per_block:
            first = self.labels[self.order[0]]
            raise LedgerError(
                self.path,
                self.start + min(self.length, self.rows_per_block),
                f"run {self.run}, policy {self._name(self.pos)} has {self.length} events, "
                f"run {self.first_run}, policy {first} has {self.rows_per_block} (in study mode "
                "every run and policy has the same events: rows lost or repeated?)",
            )

    def _end_run(self, line: int) -> None:
        if not self.tasks and self.pos != len(self.order) - 1:
            raise LedgerError(
                self.path, line, f"run {self.run} has no rows of policy {self._name(self.pos + 1)}"
            )

    def _missing(self, line: int, runs: range, what: str) -> None:
        lost = [r for r in runs if r not in self.expected.failed]
        if lost:
            shown = ", ".join(map(str, lost[:5])) + (", ..." if len(lost) > 5 else "")
            raise LedgerError(
                self.path,
                line,
                f"{what}: run(s) {shown} missing (and not listed in {FAILED_RUNS_FILE})",
            )

    def finish(self, line: int) -> None:
        """The ledger ended; ``line`` is the line after its last row."""
        if self.pos < 0:
            raise LedgerError(self.path, line, "the ledger has a header but no rows")
        self._close_block()
        self._end_run(line)
        if self.expected.runs is not None:
            self._missing(
                line,
                range(self.run + 1, self.expected.runs),
                f"the ledger ends after run {self.run}",
            )


def value_problem(frame: pd.DataFrame, last: str) -> tuple[int, str] | None:
    """The first row of a parsed chunk whose numbers no ledger holds, and why.

    Each check first asks one question of the whole column (a finite sum has no NaN
    or inf; a minimum of 0 has no negative), so a good chunk costs one pass a column.
    """
    found: list[tuple[int, str]] = []

    def first(mask: np.ndarray, describe) -> None:
        hit = np.flatnonzero(mask)
        if len(hit):
            found.append((int(hit[0]), describe(int(hit[0]))))

    for column in FINITE_COLUMNS:
        if column in frame.columns:
            values = frame[column].to_numpy()
            if not np.isfinite(values.sum()):
                first(
                    ~np.isfinite(values),
                    lambda i, c=column, v=values: f"{c} is {v[i]} (expected a finite number)",
                )
    if REGRET in frame.columns:
        regret = frame[REGRET].to_numpy()
        if regret.min() < 0:
            scale = np.abs(frame[REWARD].to_numpy()) if REWARD in frame.columns else 0.0
            first(
                regret < -1e-9 * np.maximum(1.0, scale),
                lambda i: (
                    f"regret is {regret[i]} (regret is oracle_reward - reward: never negative)"
                ),
            )
    if ASLEEP in frame.columns and frame[ASLEEP].dtype != bool:
        text = frame[ASLEEP].astype(str).str.strip().str.lower()
        values = frame[ASLEEP].to_numpy()
        first(
            ~text.isin(_BOOL_TEXT).to_numpy(),
            lambda i: f"asleep is {values[i]!r} (expected True or False)",
        )
    if last in frame.columns:
        column = frame[last]
        numeric = pd.api.types.is_float_dtype(column)
        if not numeric or np.isnan(column.to_numpy().sum()):
            first(
                column.isna().to_numpy(),
                lambda i: f"the last column, {last}, is empty or not a number",
            )
    return min(found) if found else None


def check_chunk(
    chunk: pd.DataFrame,
    structure: Structure,
    last: str,
    done: int,
    refuse: Callable[[int, str], LedgerError],
) -> None:
    """Every rule on one chunk whose first row follows ``done`` rows (CSV and Parquet alike).

    Raises ``refuse(line, message)`` for the first problem in the file's order: a
    structure problem (order, gaps, runs) before a bad value only if it comes first.
    """
    bad = value_problem(chunk, last)
    try:
        pid = structure.ids_of(chunk[POLICY])
        structure.check(chunk[RUN].to_numpy(), pid, chunk[EVENT].to_numpy(), done)
    except LedgerError as exc:
        if bad is None or exc.line is None or exc.line <= done + bad[0] + 2:
            raise refuse(exc.line or done + 2, exc.message) from None
    if bad is not None:
        raise refuse(done + bad[0] + 2, bad[1])
