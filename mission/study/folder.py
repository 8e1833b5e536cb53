"""The results folder: manifest, parts and their checksums, verification, study files.

Each finished run is committed as one part, ``<out>/<cell>/.parts/run-NNNNNN-ROWS-
CHECKSUM.csv`` (``.parquet`` for a Parquet ledger; ``ledger.contract.part_name``):
its name is its record. On resume
every kept part is checked against its record before it counts; a cell's ledger
counts as complete only when it matches its own record (``LEDGER_RECORD_FILE``).
"""

from __future__ import annotations

import functools
import hashlib
import json
import shutil
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ledger import parquet as ledger_parquet
from ledger import record as ledger_record
from ledger.contract import (
    CELL,
    COMPLETION_COLUMNS,
    COMPLETION_PART_GLOB,
    COMPLETION_PART_PREFIX,
    COMPLETIONS_FILE,
    FAILED_RUNS_FILE,
    IN_PROGRESS_DIR,
    LEDGER_FILE,
    LEDGER_FILE_GZ,
    LEDGER_FILE_PARQUET,
    LEDGER_RECORD_FILE,
    LOCK_FILE,
    MANIFEST_FILE,
    N_ACTORS,
    N_CREW,
    N_GROUND,
    N_SUBTASKS,
    PARTS_DIR,
    PARTS_HEADER_FILE,
    RESOLVED_SCENARIO_FILE,
    RUNS_FILE,
    SWEEP_FILE,
    parse_part_name,
    part_glob,
)
from ledger.files import atomic_write
from mission.config import Cell, Scenario, expand_sweep
from mission.study.errors import StudyError
from mission.study.lock import NOT_A_STUDY, check_output_folder, held_elsewhere

#: the header of ``COMPLETIONS_FILE``, which every completions part's checksum covers
COMPLETIONS_HEADER = (",".join(COMPLETION_COLUMNS) + "\n").encode()


def part_hash(fingerprint: str, cell: str, run: int, header: bytes) -> Any:
    """The hash of a part's identity and header, ready for its bytes (``part_digest``)."""
    # sha256 (truncated to 128 bits in the name): with the CPU's SHA instructions it
    # hashes a 2.4 MB part in about 2 ms, faster here than blake2b
    h = hashlib.sha256(f"mission-sim part\0{fingerprint}\0{cell}\0{run}\0".encode())
    h.update(header)
    h.update(b"\0")
    return h


def part_digest(fingerprint: str, cell: str, run: int, header: bytes, data: bytes) -> str:
    """The checksum of one run's part: its bytes, the header they are joined under,
    and which study, cell and run they belong to (a part copied over another run's,
    or from another study's folder, does not verify)."""
    h = part_hash(fingerprint, cell, run, header)
    h.update(data)
    return h.hexdigest()[:32]


@dataclass
class CellOutput:
    """One cell's folder: manifest, parts, ledger."""

    cell: Cell
    folder: Path
    compress: bool
    #: ``output.format``: ``csv`` parts and ledger, or ``parquet``
    format: str = "csv"
    #: run -> file name of its part, for parts known good in this invocation (committed
    #: now, or kept and verified on resume): the only parts ever joined
    verified: dict[int, str] = field(default_factory=dict, repr=False)
    #: task mode: run -> file name of its verified completions part (``tasks.csv`` rows)
    completions: dict[int, str] = field(default_factory=dict, repr=False)
    #: ``stop:``: the runs the cell keeps once its rule stopped it (None: every run)
    stop_at: int | None = None
    #: ``stop:``: why the cell stopped, for its record
    stop_reason: str | None = None

    @property
    def runs_kept(self) -> int:
        """The runs the cell's ledger holds when done: where ``stop:`` stopped it, else
        every run of the scenario."""
        return self.cell.scenario.runs if self.stop_at is None else self.stop_at

    def note_committed(self, run: int, part: str) -> None:
        """Count ``part`` as run ``run``'s verified part."""
        self.verified[run] = part

    @property
    def parts(self) -> Path:
        """The folder of the header and, for a CSV ledger, the runs' parts."""
        return self.folder / PARTS_DIR

    @property
    def run_parts(self) -> Path:
        """Where the runs' parts are committed: ``parts``, or for a Parquet ledger the
        dataset folder itself (each part is one of its files: nothing is joined)."""
        return self.ledger_path if self.format == "parquet" else self.parts

    @property
    def runs_only(self) -> bool:
        """``output.keep: runs``: the parts are runs.csv's rows, joined into it (the
        cell's recorded ledger); no per-event ledger is written."""
        return self.cell.scenario.output.keep == "runs"

    @property
    def ledger_path(self) -> Path:
        if self.runs_only:
            return self.folder / RUNS_FILE
        if self.format == "parquet":
            return self.folder / LEDGER_FILE_PARQUET
        return self.folder / (LEDGER_FILE_GZ if self.compress else LEDGER_FILE)

    @property
    def record_path(self) -> Path:
        return self.folder / LEDGER_RECORD_FILE

    @property
    def task_mode(self) -> bool:
        """Whether the cell writes ``COMPLETIONS_FILE`` beside its ledger."""
        return self.cell.scenario.failures.mode == "tasks"

    @functools.cached_property
    def fingerprint(self) -> str:
        return self.cell.scenario.fingerprint()

    def _part_files(self) -> Iterator[Path]:
        if self.run_parts.is_dir():
            yield from self.run_parts.glob(part_glob(self.format))

    def done_runs(self) -> set[int]:
        """Runs with a part on disk (not yet verified: see ``verify_kept``)."""
        done: set[int] = set()
        for path in self._part_files():
            parsed = parse_part_name(path.name)
            if parsed is not None:
                done.update(self._runs_in(path, parsed[0]))
        return done

    def _runs_in(self, path: Path, first: int) -> tuple[int, ...]:
        """The runs a part holds: one CSV part, one run; a Parquet file, a work item's."""
        if self.format != "parquet":
            return (first,)
        return ledger_parquet.runs_of(path) or (first,)

    def verify_kept(self) -> list[tuple[int, str]]:
        """Check every kept part against its record; remove those that fail.

        Returns (run, why) for each part removed; the runs that passed are in
        ``verified``. Each part is read once, a block at a time.
        """
        runs = self.cell.scenario.runs
        header_path = self.parts / PARTS_HEADER_FILE
        header = header_path.read_bytes() if header_path.exists() else None
        rejected: list[tuple[int, str]] = []
        for path in sorted(self._part_files()):
            parsed = parse_part_name(path.name)
            if parsed is None:
                head = path.name[4:].split("-")[0].split(".")[0]
                run = int(head) if head.isdigit() else -1
                why = f"{path.name}: no record of its rows and checksum"
            else:
                run, rows, digest = parsed
                why = self._check_part(path, run, rows, digest, header)
                if why is None and run in self.verified:
                    why = "a second part for this run"
                if why is None and run >= runs:
                    why = f"not a run of this study (it has {runs})"
            held = self._runs_in(path, run) if parsed is not None else (run,)
            if why is None and any(r in self.verified for r in held[1:]):
                why = "a second part for one of its runs"
            if why is None and max(held) >= runs:
                why = f"not a run of this study (it has {runs})"
            if why is None:
                for r in held:
                    self.verified[r] = path.name
                continue
            path.unlink(missing_ok=True)
            rejected.extend((r, why) for r in held)
        if self.task_mode:
            rejected += self._verify_completions()
        if header is not None and not self.verified:
            # no part vouches for the header: write it afresh with the next part
            header_path.unlink(missing_ok=True)
        return sorted(rejected)

    def _verify_completions(self) -> list[tuple[int, str]]:
        """Task mode: a verified run counts only with its completions part, itself
        verified; else both parts go and the run is rerun. Parts of no verified run
        (a kill between the two writes) are removed."""
        found: dict[int, list[Path]] = {}
        for path in self.parts.glob(COMPLETION_PART_GLOB):
            parsed = parse_part_name(path.name, COMPLETION_PART_PREFIX)
            found.setdefault(parsed[0] if parsed else -1, []).append(path)
        rejected = []
        for run in sorted(self.verified):
            paths = found.pop(run, [])
            why = self._check_completions(run, paths)
            if why is None:
                self.completions[run] = paths[0].name
                continue
            (self.run_parts / self.verified.pop(run)).unlink(missing_ok=True)
            for path in paths:
                path.unlink(missing_ok=True)
            rejected.append((run, why))
        for paths in found.values():
            for path in paths:
                path.unlink(missing_ok=True)
        return rejected

    def _check_completions(self, run: int, paths: list[Path]) -> str | None:
        """Why a run's completions parts do not match their record, or None."""
        if not paths:
            return (
                f"its {COMPLETIONS_FILE} rows ({COMPLETION_PART_PREFIX}{run:06d}-...) are missing"
            )
        if len(paths) > 1:
            return f"{len(paths)} parts of its {COMPLETIONS_FILE} rows"
        parsed = parse_part_name(paths[0].name, COMPLETION_PART_PREFIX)
        if parsed is None:
            return f"{paths[0].name}: no record of its rows and checksum"
        data = paths[0].read_bytes()
        if (
            part_digest(self.fingerprint, self.cell.name, run, COMPLETIONS_HEADER, data)
            == parsed[2]
        ):
            return None
        lines = data.count(b"\n")
        if lines != parsed[1]:
            return f"{paths[0].name}: {lines} rows, expected {parsed[1]}"
        return f"{paths[0].name}: checksum mismatch"

    def _check_part(
        self, path: Path, run: int, rows: int, digest: str, header: bytes | None
    ) -> str | None:
        """Why the part at ``path`` does not match its record, or None when it does."""
        if header is None:
            return f"{PARTS_HEADER_FILE} is missing"
        h = part_hash(self.fingerprint, self.cell.name, run, header)
        lines = 0
        first = b""
        with open(path, "rb") as fh:
            while chunk := fh.read(1 << 20):
                if not first:
                    first = chunk[:32]
                h.update(chunk)
                lines += chunk.count(b"\n")
        if h.hexdigest()[:32] == digest:
            return None
        if self.format == "parquet":
            # a Parquet part's footer says its rows; a damaged one says nothing
            lines = ledger_parquet.part_rows(path)
            if lines is None:
                return "not a readable Parquet file"
            owner = str(ledger_parquet.first_run_of(path)).encode()
        else:
            owner = first.split(b",", 1)[0]
        if lines != rows:
            return f"{lines} rows, expected {rows}"
        if owner.isdigit() and int(owner) != run:
            return f"holds the rows of run {int(owner)}"
        return "checksum mismatch"

    def ledger_problem(self, failed: frozenset[int] = frozenset()) -> str | None:
        """Why this cell's ledger does not match its manifest (every run but ``failed``,
        joined in run order, as its record says), or None when it does.

        Sizes and names only, no hashing: is the cell finished? ``record_problems``
        reads every byte (before a finished ledger is used again).
        """
        name = self.ledger_path.name
        where = f"{self.cell.name}/{name}" if self.cell.name else name
        if not self.ledger_path.exists():
            return f"{where} is missing"
        try:
            record = json.loads(self.record_path.read_text())
            joined, missing = record["joined"], record["missing"]
        except (OSError, ValueError, KeyError, TypeError):
            return f"{where} has no valid record ({LEDGER_RECORD_FILE}) of the runs it holds"
        try:
            found = ledger_record.problems(self.folder, quick=True)
        except ledger_record.RecordError as exc:
            found = [exc]
        if found:
            return f"{self.cell.name + '/' if self.cell.name else ''}{found[0].path.relative_to(self.folder)} {found[0].why}"
        runs = self.cell.scenario.runs
        if record.get("stopped") and record.get("asked") == runs:
            runs = record.get("runs")  # stop: the first runs, where the rule was met
        if record.get("runs") != runs or joined + len(missing) != runs:
            return f"{where} holds {joined} run(s) of {record.get('runs')}, expected {runs}"
        if set(missing) != set(failed):
            lacking = sorted(set(missing) - set(failed))
            return (
                f"{where} lacks run(s) {_runs_text(lacking)}"
                if lacking
                else (f"{where} holds run(s) its record lists as failed")
            )
        if not missing and (self.folder / FAILED_RUNS_FILE).exists():
            return f"{where} is whole but {FAILED_RUNS_FILE} is still beside it"
        if self.task_mode and joined and not (self.folder / COMPLETIONS_FILE).exists():
            return f"{self.cell.name + '/' if self.cell.name else ''}{COMPLETIONS_FILE} is missing"
        return None

    def record_problems(self) -> list[ledger_record.RecordError]:
        """Every file of the finished ledger (and side table) that differs from its
        record, each byte read (``ledger.record.problems``)."""
        try:
            return ledger_record.problems(self.folder)
        except ledger_record.RecordError as exc:
            return [exc]

    @property
    def complete(self) -> bool:
        """The ledger holds every run and matches its record: the record is written
        after the ledger, and a failure list is removed only once a full ledger
        replaced the partial one."""
        return self.ledger_problem() is None


def _runs_text(runs: list[int], most: int = 10) -> str:
    shown = ", ".join(map(str, runs[:most]))
    return shown + (f" and {len(runs) - most} more" if len(runs) > most else "")


def finished_runs(scenario: Scenario, out: Path) -> int:
    """How many runs of the study in ``out`` are on disk (parts or a whole ledger)."""
    total = 0
    for cell in expand_sweep(scenario):
        c = CellOutput(
            cell,
            out / cell.name if cell.name else out,
            scenario.output.compress,
            scenario.output.format,
        )
        if c.complete:
            # a ledger that stop: ended early holds the runs its record says
            record = ledger_record.read_record(c.folder) or {}
            total += record.get("runs", cell.scenario.runs)
        else:
            total += len(c.done_runs())
    return total


def _manifest(scenario: Scenario) -> dict[str, Any]:
    manifest = {
        "scenario": scenario.name,
        "fingerprint": scenario.fingerprint(),
        "seed": scenario.seed,
        "runs": scenario.runs,
    }
    if scenario.output.keep != "events":
        # only when not the default: a study keeping events writes what it always did
        manifest["keep"] = scenario.output.keep
    return manifest


def prepare_output(scenario: Scenario, out: Path, resume: bool, force: bool) -> None:
    """Check the output folder: refuse to mix studies, clear it for a fresh start.

    ``resume`` continues the study in ``out`` (an absent or empty folder simply
    starts it); ``force`` replaces another study's results, but never the contents
    of a folder that is not a mission-sim study at all. Without either, a folder
    that already holds runs of this same study is refused rather than emptied: the
    runs could be hours of work. The caller holds ``out``'s lock (``lock_folder``).
    """
    manifest_path = out / MANIFEST_FILE
    check_output_folder(out)
    existing = None
    if manifest_path.exists():
        try:
            existing = json.loads(manifest_path.read_text())
        except (OSError, ValueError):
            existing = {}
    non_empty = out.exists() and any(child.name != LOCK_FILE for child in out.iterdir())
    mine = _manifest(scenario)
    if resume and non_empty:
        if existing is None:
            raise StudyError(f"{out}: nothing to resume (no {MANIFEST_FILE} in this folder)")
        if existing.get("fingerprint") != mine["fingerprint"]:
            what = "scenario"
            kept, keep = existing.get("keep", "events"), mine.get("keep", "events")
            if kept != keep:
                raise StudyError(
                    f"{out}: cannot resume: this study keeps {kept} (output.keep: {kept}) "
                    f"and the scenario now says output.keep: {keep}; a folder keeps one or "
                    f"the other (resume with output.keep: {kept}, use a new --out, or "
                    "--force to start over)"
                )
            if existing.get("seed") != mine["seed"]:
                what = f"seed (was {existing.get('seed')}, now {mine['seed']})"
            elif existing.get("runs") != mine["runs"]:
                what = f"number of runs (was {existing.get('runs')}, now {mine['runs']})"
            elif existing.get("scenario") != mine["scenario"]:
                what = f"scenario (was {existing.get('scenario')!r}, now {mine['scenario']!r})"
            raise StudyError(
                f"{out}: cannot resume: the {what} changed since this study was started "
                "(resume with the same scenario and seed, use a new --out, or --force to start over)"
            )
        _clean_stale(out)
        return
    if non_empty and existing is None:
        raise StudyError(NOT_A_STUDY.format(out=out, manifest=MANIFEST_FILE))
    foreign = existing is not None and existing.get("fingerprint") != mine["fingerprint"]
    if non_empty and foreign and not force:
        raise StudyError(
            f"{out}: folder is not empty and holds another study's results "
            f"({existing.get('scenario')!r}, seed {existing.get('seed')}) "
            "(choose another --out, --resume to continue the same study, or --force to overwrite)"
        )
    if non_empty and not foreign and not force:
        kept = finished_runs(scenario, out)
        total = sum(c.scenario.runs for c in expand_sweep(scenario))
        if kept:
            state = "all" if kept >= total else f"{kept} of"
            raise StudyError(
                f"{out}: already holds {state} {total} run(s) of this study; nothing was "
                "deleted (--resume continues it and reruns only what is missing; "
                "--force deletes them and starts over)"
            )
    if non_empty:
        # a cell folder under it may be another process's study: then nothing goes
        for child in out.iterdir():
            holder = held_elsewhere(child) if child.is_dir() else None
            if holder is not None:
                raise StudyError(
                    f"{child}: in use by another mission-sim process (PID {holder}); "
                    f"nothing in {out} was deleted (wait for it to finish, or choose another --out)"
                )
        for child in out.iterdir():
            if child.name == LOCK_FILE:
                continue  # held by this study
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
    try:
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(manifest_path, json.dumps(mine, indent=2) + "\n")
    except OSError as exc:
        raise StudyError(
            f"{out}: cannot write into the output folder: {exc.strerror} "
            "(expected a folder you can write to; choose another --out)"
        ) from None


def _clean_stale(out: Path) -> None:
    """Remove what a killed study may leave: half-written temporary files (never
    under a final name: writes are atomic) and in-progress markers."""
    shutil.rmtree(out / IN_PROGRESS_DIR, ignore_errors=True)
    for tmp in out.rglob(".*.tmp"):
        tmp.unlink(missing_ok=True)


def top_resolved_yaml(scenario: Scenario) -> str:
    """The study folder's ``RESOLVED_SCENARIO_FILE``: a sweep's as written, sweep kept,
    since each cell's folder holds that cell's own resolved scenario."""
    if scenario.sweep is None:
        return scenario.resolved_yaml()
    from mission.config.yaml_reader import dump_yaml

    return dump_yaml(scenario.source_data, default_flow_style=False)


def write_cell_metadata(c: CellOutput) -> None:
    """Create the cell's folder with its resolved scenario, the file that repeats it."""
    c.folder.mkdir(parents=True, exist_ok=True)
    atomic_write(c.folder / RESOLVED_SCENARIO_FILE, c.cell.scenario.resolved_yaml())


def write_sweep_index(out: Path, cells: list[CellOutput]) -> None:
    """``SWEEP_FILE``: one row per cell, its folder, swept values and actor counts."""
    import pandas as pd

    rows = []
    for c in cells:
        s = c.cell.scenario
        rows.append(
            {
                CELL: c.cell.name,
                **{
                    k: (json.dumps(v) if isinstance(v, list | dict) else v)
                    for k, v in c.cell.values.items()
                },
                N_ACTORS: len(s.actors),
                N_CREW: sum(a.kind == "crew" for a in s.actors),
                N_GROUND: sum(a.kind == "ground" for a in s.actors),
                N_SUBTASKS: len(s.subtasks),
            }
        )
    atomic_write(out / SWEEP_FILE, pd.DataFrame(rows).to_csv(index=False, lineterminator="\n"))
