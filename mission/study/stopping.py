"""``stop:``: a study, and each sweep cell, ends at the first look at which its answer
is known (``analysis.sequential.rule_stop``), judged on its committed runs in run order.

The rule looks after ``min_runs`` runs, then every ``block`` runs, and only once every
run before the look is committed, so where a cell stops depends on its runs' values,
never on how many workers ran them or in which order they finished; runs past that
point that a parallel worker had already finished are left out of the ledger, which
therefore holds the first ``n`` runs, the same bytes as the first ``n`` of a study
that ran them all. Each run's value of the primary metric is read once, from its
committed part (the rows runs.csv is made from, through the same ``per_run`` and
``completions_per_run``), when the first look that needs it is taken, with the other
new runs of that look (one table, one ``per_run``: read a run at a time, pandas'
overhead made the parent the study's bottleneck); a look then costs a few arithmetic
operations on those per-run numbers, never a reread of the ledger.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from analysis.sequential import Stop, looks, rule_stop
from ledger.contract import PARTS_HEADER_FILE, POLICY, RUN, TASKS_DONE
from mission.config import StopRule
from mission.study.folder import COMPLETIONS_HEADER, CellOutput


def cell_metric(c: CellOutput) -> tuple[str, bool]:
    """(the per-run column, lower is better) of the cell's primary metric, as the
    analysis resolves ``analysis.primary`` (``choose_primary``; tasks.csv is always
    written in task mode)."""
    from analysis.primary import choose_primary

    m = choose_primary(c.cell.scenario.analysis.primary, c.task_mode, c.task_mode).metric
    return m.column, m.lower_is_better


@dataclass
class CellStop:
    """One cell's rule: the committed runs' values and where the cell stops."""

    c: CellOutput
    rule: StopRule
    column: str
    lower_is_better: bool
    #: run -> policy -> value of the primary metric, for the runs the looks so far read
    values: dict[int, dict[str, float]] = field(default_factory=dict, repr=False)
    #: committed runs (their values are read when a look needs them, a look's at once)
    committed: set[int] = field(default_factory=set, repr=False)
    #: runs that failed for good: they hold no value and do not hold the looks back
    failed: set[int] = field(default_factory=set)
    names: list[str] = field(default_factory=list)
    #: where the rule stopped the cell (None: it has not yet)
    stop: Stop | None = None
    _looks: list[int] = field(default_factory=list, repr=False)
    _next: int = 0  # index into ``_looks`` of the next look to take
    _prefix: int = 0  # runs 0 .. _prefix - 1 are committed or failed
    #: the cell's ledger already held this many runs (a stopped cell resumed)
    held: int = 0

    def __post_init__(self) -> None:
        runs = self.c.cell.scenario.runs
        self._looks = looks(runs, self.rule.min_runs, self.rule.block)

    @property
    def runs(self) -> int:
        """The runs the cell keeps: the stopping point (or the runs its ledger already
        held, when more: a committed run is never dropped), else every run asked."""
        if self.stop is None:
            return self.c.cell.scenario.runs
        return max(self.stop.runs, self.held)

    @property
    def stopped(self) -> bool:
        return self.stop is not None

    def wanted(self, run: int) -> bool:
        """Whether ``run`` is still needed (not past the point where the cell stopped)."""
        return self.stop is None or run < self.runs

    def certain(self, run: int) -> bool:
        """Whether ``run`` is needed whatever the looks not yet taken say: it comes
        before the next of them (or the cell has stopped, and it is before the point)."""
        if self.stop is not None:
            return run < self.runs
        return self._next >= len(self._looks) or run < self._looks[self._next]

    def boundaries(self) -> list[int]:
        """The looks: work items never span one, so a cell that stops there has no run
        past it in a work item it needed."""
        return list(self._looks)

    def add(self, run: int) -> None:
        """Note ``run`` committed (its part verified)."""
        self.committed.add(run)

    def fail(self, run: int) -> None:
        self.failed.add(run)

    def look(self) -> Stop | None:
        """Take every look whose runs are all committed; the stop once one is met (or
        the last look is taken), else None."""
        runs = self.c.cell.scenario.runs
        while self._prefix < runs and (
            self._prefix in self.committed or self._prefix in self.failed
        ):
            self._prefix += 1
        while self.stop is None and self._next < len(self._looks):
            n = self._looks[self._next]
            if n > self._prefix:
                break
            self._next += 1
            unread = [r for r in range(n) if r in self.committed and r not in self.values]
            self.values.update(part_values(self.c, unread, self.column))
            if not self.names and self.values:
                self.names = list(next(iter(self.values.values())))
            kept = [r for r in range(n) if r in self.values]
            table = np.array([[self.values[r][p] for p in self.names] for r in kept])
            if len(kept) < 2:
                continue
            found = rule_stop(
                table,
                self.names,
                self.c.cell.scenario.analysis.crossover_reference,
                self.lower_is_better,
                self.rule.half_width,
                self.rule.min_runs,
                self.rule.block,
                self.rule.relative,
            )
            # rule_stop takes every look up to the last run it is given: this one is
            # the first not yet met (the earlier ones were not)
            if found.reached or n == runs:
                self.stop = Stop(n, found.reached, found.half_width, found.target)
        return self.stop

    def record(self, before: dict[str, Any] | None = None) -> dict[str, Any]:
        """The cell's entry in study.json's ``stopped``; ``before``: its entry there
        already (a cell finished before this invocation keeps the account of the one
        that ran it, why it stopped where it did: a resume changes nothing there)."""
        asked = self.c.cell.scenario.runs
        entry: dict[str, Any] = {"runs_done": self.runs, "runs_asked": asked}
        if self.stop is None:
            if self.held >= asked:
                if before:
                    return before
                entry["reason"] = "every run was done before this invocation"
            else:
                entry["runs_done"] = len(self.committed)  # committed so far
                entry["reason"] = "not yet stopped: the study was interrupted"
            return entry
        reason = self.stop.reason()
        if self.held > self.stop.runs:
            reason += (
                f"; the ledger already held {self.held} runs (an earlier, tighter rule), kept whole"
            )
        entry.update(
            reason=reason,
            reached=self.stop.reached,
            half_width=self.stop.half_width,
            target=self.stop.target,
        )
        return entry


def part_values(c: CellOutput, runs: list[int], column: str) -> dict[int, dict[str, float]]:
    """Run -> policy -> value of the primary metric of ``runs``, from their committed
    parts (in task mode, their tasks.csv rows): the numbers runs.csv holds for them.
    The runs of one look are read together: one table, one ``per_run``."""
    import pandas as pd

    from analysis.runs import per_run

    if not runs:
        return {}
    if column == TASKS_DONE:
        # tasks.csv's rows of the runs, summed over robots: runs.csv's tasks_completed
        from analysis.task_outcomes import completions_per_run

        rows = b"".join((c.parts / c.completions[r]).read_bytes() for r in runs)
        table = completions_per_run(
            pd.read_csv(
                io.BytesIO(COMPLETIONS_HEADER + rows),
                dtype={POLICY: str, "robot": str},
                keep_default_na=False,
            )
        )
    elif c.runs_only:
        # output.keep: runs: the parts are the runs' rows of runs.csv already
        from analysis.runs import from_kept_runs

        header = (c.parts / PARTS_HEADER_FILE).read_bytes()
        data = b"".join((c.parts / c.verified[r]).read_bytes() for r in runs)
        table = from_kept_runs(
            pd.read_csv(io.BytesIO(header + data), dtype={POLICY: str}, keep_default_na=False)
        )
    else:
        table = per_run(_parts_frame(c, runs))
    out: dict[int, dict[str, float]] = {r: {} for r in runs}
    for p, r, v in zip(table[POLICY], table[RUN], table[column], strict=True):
        out[int(r)][str(p)] = float(v)
    return out


def _parts_frame(c: CellOutput, runs: list[int]) -> Any:
    """The ledger rows of ``runs``, from their committed parts, as ``read_ledger`` reads
    them."""
    import pandas as pd

    from ledger.read import parquet_frame, parse_options, tidy

    needed = ["run", "policy", "event", "regret", "cum_regret", "reward"]
    if c.format == "parquet":
        from ledger import parquet

        frames = []
        # a Parquet part holds a work item's runs: each file is read once
        for name in dict.fromkeys(c.verified[r] for r in runs):
            path = c.run_parts / name
            names = parquet.read_schema(path).names
            table = parquet.read_table(path, columns=[n for n in needed if n in names])
            frame = tidy(parquet_frame(table))
            frames.append(frame[frame[RUN].isin(runs)])
        return tidy(pd.concat(frames, ignore_index=True))
    header = (c.parts / PARTS_HEADER_FILE).read_bytes()
    wanted = [n for n in header.decode().strip().split(",") if n in needed]
    data = b"".join((c.run_parts / c.verified[r]).read_bytes() for r in runs)
    return tidy(pd.read_csv(io.BytesIO(header + data), **parse_options(wanted)))


def stopped_record(c: CellOutput) -> dict[str, Any] | None:
    """The record of a finished cell that ``stop:`` ended early (None: any other)."""
    import json

    try:
        record = json.loads(c.record_path.read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or not record.get("stopped"):
        return None
    if record.get("asked") != c.cell.scenario.runs or c.ledger_problem() is not None:
        return None
    return record


def reopen(c: CellOutput) -> int:
    """Turn the ledger of a cell that stopped early back into the parts it was joined
    from, so that a resumed study with another rule (or none) continues it: the runs it
    holds are kept (and verified as parts), never run again. The record goes last, so a
    kill half-way leaves the finished cell as it was. The runs it held."""
    import gzip

    from ledger.contract import (
        COMPLETIONS_FILE,
        completion_part_name,
        part_name,
    )
    from ledger.csvtext import header_line
    from ledger.files import atomic_write

    record = stopped_record(c)
    held = int(record["runs"]) if record else 0
    c.parts.mkdir(parents=True, exist_ok=True)
    if c.format == "parquet":
        from ledger import parquet

        first = next(iter(sorted(c.ledger_path.glob("*.parquet"))), None)
        if first is not None:
            names = parquet.read_schema(first).names
            atomic_write(c.parts / PARTS_HEADER_FILE, header_line(names), durable=False)
    elif c.runs_only:
        # runs.csv is joined policy by policy: a run's part is its lines, in order
        with open(c.ledger_path, "rb") as fh:
            header = fh.readline()
            atomic_write(c.parts / PARTS_HEADER_FILE, header, durable=False)
            column = header.decode().rstrip("\n").split(",").index(RUN)
            by_run: dict[int, list[bytes]] = {}
            for line in fh:
                by_run.setdefault(int(line.split(b",")[column]), []).append(line)
        for run in sorted(by_run):
            _write_part(c, part_name, header, run, by_run[run])
    else:
        opener = gzip.open if c.compress else open
        with opener(c.ledger_path, "rb") as fh:
            header = fh.readline()
            atomic_write(c.parts / PARTS_HEADER_FILE, header, durable=False)
            _split(fh, header, part_name, c)
    if c.task_mode and (c.folder / COMPLETIONS_FILE).exists():
        with open(c.folder / COMPLETIONS_FILE, "rb") as fh:
            fh.readline()
            _split(fh, COMPLETIONS_HEADER, completion_part_name, c)
    c.record_path.unlink(missing_ok=True)
    return held


def _split(fh: Any, header: bytes, name: Any, c: CellOutput) -> None:
    """Write each run's lines of ``fh`` (a joined table, run first) as that run's part."""
    run, lines = None, []
    for line in fh:
        owner = int(line.split(b",", 1)[0])
        if owner != run:
            if run is not None:
                _write_part(c, name, header, run, lines)
            run, lines = owner, []
        lines.append(line)
    if run is not None:
        _write_part(c, name, header, run, lines)


def _write_part(c: CellOutput, name: Any, header: bytes, run: int, lines: list[bytes]) -> None:
    """One run's lines as its part, named by ``name`` with the checksum a worker gives it."""
    from ledger.files import atomic_write
    from mission.study.folder import part_digest

    data = b"".join(lines)
    part = name(run, len(lines), part_digest(c.fingerprint, c.cell.name, run, header, data))
    atomic_write(c.parts / part, data, durable=False)


def record_stops(out: Any, stops: dict[str, CellStop]) -> None:
    """study.json's account of ``stop:``: per cell ("" for a study without a sweep) the
    runs done, the runs asked and why it stopped, and the study's totals (removed when
    the study was resumed without a rule). Best effort, as the invocations are."""
    import json
    from pathlib import Path

    from ledger.contract import MANIFEST_FILE
    from ledger.files import atomic_write

    path = Path(out) / MANIFEST_FILE
    try:
        data = json.loads(path.read_text())
        if stops:
            before = data.get("stopped") if isinstance(data.get("stopped"), dict) else {}
            entries = {name: st.record(before.get(name)) for name, st in stops.items()}
            data["runs_done"] = sum(e["runs_done"] for e in entries.values())
            data["runs_asked"] = sum(e["runs_asked"] for e in entries.values())
            data["stopped"] = entries
        elif "stopped" not in data:
            return
        else:
            for key in ("runs_done", "runs_asked", "stopped"):
                data.pop(key, None)
        atomic_write(path, json.dumps(data, indent=2) + "\n")
    except (OSError, ValueError, AttributeError):
        return
