"""The results contract: every file name, column name and column type of a study's output.

This module is the single source of truth for what the simulator writes and what
readers may rely on; ``docs/ledger.md`` describes the same columns for people (a test
checks the two agree). The writers (``ledger``, ``mission.study``, ``mission.cli``) and
the readers (``analysis``) import their names from here.

It lives in ``ledger``, a package neither ``mission`` nor ``analysis`` (both import it),
and imports only the standard library (not even pandas), so it costs nothing to import
in a worker. ``policies`` imports neither package; a policy is handed its warm-start rows
(``policies.warmstart.LoggedRows``) by the simulator instead of reading a ledger.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

# --------------------------------------------------------------------------- files

LEDGER_FILE = "ledger.csv"
#: the ledger when ``output.compress`` is true
LEDGER_FILE_GZ = "ledger.csv.gz"
#: the ledger when ``output.format`` is ``parquet`` (columnar, one row group per few runs)
LEDGER_FILE_PARQUET = "ledger.parquet"
LEDGER_NAMES = (LEDGER_FILE, LEDGER_FILE_GZ, LEDGER_FILE_PARQUET)
#: ``output.format``'s values: the CSV is the default, the one ``pandas.read_csv`` reads
LEDGER_FORMATS = ("csv", "parquet")
#: what ``output.format: parquet`` needs, and how to get it
PARQUET_EXTRA_HINT = (
    "needs pyarrow (a dependency of mission-sim that is missing here): pip install pyarrow"
)


def is_parquet(path: object) -> bool:
    """A ledger written as Parquet (by its name: ``.parquet``)."""
    return str(path).endswith(".parquet")


def ledger_in(folder: Path) -> Path | None:
    """The ledger of a result folder (a CSV file, a Parquet dataset folder, or a single
    Parquet file of format version 1), or None when it has none."""
    for name in LEDGER_NAMES:
        path = Path(folder) / name
        if path.is_file() or (is_parquet(name) and path.is_dir()):
            return path
    return None


TRACE_FILE = "trace.csv"
TRACE_NAMES = (TRACE_FILE, "trace.csv.gz")
#: a sweep's index of cells, one row per cell (column ``cell`` names its folder)
SWEEP_FILE = "sweep.csv"
#: the scenario as run, every default filled in (``runs``, ``policies`` ...)
RESOLVED_SCENARIO_FILE = "scenario.resolved.yaml"
#: a study folder's manifest (fingerprint, cells), for resume
MANIFEST_FILE = "study.json"
#: the runs of a cell committed so far, one file per run, while the study runs
PARTS_DIR = ".parts"
#: the ledger header, written once into ``PARTS_DIR``
PARTS_HEADER_FILE = "header.csv"
#: a study on a remote executor (Dask) writes a random token here, in ``PARTS_DIR``: a
#: worker that reads it shares the study's disk and commits its runs' parts itself
DISK_TOKEN_FILE = ".disk-token"
SUMMARY_FILE = "summary.csv"
#: where ``analyze`` puts a summary that differs from the study's own ``SUMMARY_FILE``
SUMMARY_BESIDE_FILE = "summary.analyze.csv"
#: runs that failed after every retry (column ``run``)
FAILED_RUNS_FILE = "failed_runs.csv"


#: what a cell's joined ledger holds (runs, rows, bytes, digest), written after the
#: ledger: a ledger counts as complete only when it matches its record
LEDGER_RECORD_FILE = "ledger.record.json"
#: a results folder's lock (an ``flock``), holding the PID of the process writing it
LOCK_FILE = ".lock"
#: one empty file per work item a worker process has started, while the study runs:
#: after a worker dies, they tell the runs it was running from those it never began
IN_PROGRESS_DIR = ".running"

#: every run's part inside ``PARTS_DIR`` (``part_name``), CSV ledgers
PART_GLOB = "run-*.csv"
#: the file suffix of a part, by ``output.format``
PART_SUFFIXES = {"csv": ".csv", "parquet": ".parquet"}


def part_glob(format: str = "csv") -> str:
    """Every run's part of a ledger written in ``format``."""
    return "run-*" + PART_SUFFIXES[format]


def part_name(run: int, rows: int, digest: str, format: str = "csv") -> str:
    """A part's file name carries its record (run, rows, checksum): the one rename that
    commits the part commits its record with it, so neither exists without the other."""
    return f"run-{run:06d}-{rows}-{digest}{PART_SUFFIXES[format]}"


def parse_part_name(name: str, prefix: str = "run-") -> tuple[int, int, str] | None:
    """(run, rows, digest) from ``part_name`` (either format) or, with ``prefix``
    ``COMPLETION_PART_PREFIX``, ``completion_part_name``; None for any other name."""
    suffix = next((s for s in PART_SUFFIXES.values() if name.endswith(s)), None)
    if not name.startswith(prefix) or suffix is None:
        return None
    fields = name[len(prefix) : -len(suffix)].split("-")
    if len(fields) != 3 or not (fields[0].isdigit() and fields[1].isdigit()):
        return None
    if len(fields[2]) != 32 or any(ch not in "0123456789abcdef" for ch in fields[2]):
        return None
    return int(fields[0]), int(fields[1]), fields[2]


#: task mode: each run's rows of ``COMPLETIONS_FILE``, committed beside its ledger part
COMPLETION_PART_PREFIX = "tasks-"
COMPLETION_PART_GLOB = COMPLETION_PART_PREFIX + "*.csv"


def completion_part_name(run: int, rows: int, digest: str) -> str:
    """A run's completions part, named like its ledger part (its record in its name)."""
    return f"{COMPLETION_PART_PREFIX}{run:06d}-{rows}-{digest}.csv"


# --------------------------------------------------------------------------- ledger columns

RUN = "run"
SEED = "seed"
POLICY = "policy"
EVENT = "event"
TICK = "tick"
HOURS = "hours"
ROBOT = "robot"
SUBTASK = "subtask"
ACTOR = "actor"
LOCATION = "location"
ASLEEP = "asleep"
PROBABILITY = "probability"
BENEFIT = "benefit"
COST = "cost"
REWARD = "reward"
OBSERVED_REWARD = "observed_reward"
ORACLE_ACTOR = "oracle_actor"
ORACLE_REWARD = "oracle_reward"
REGRET = "regret"
CUM_REGRET = "cum_regret"

#: every ledger's columns, in file order; the context columns follow them
BASE_COLUMNS = (
    RUN,
    SEED,
    POLICY,
    EVENT,
    TICK,
    HOURS,
    ROBOT,
    SUBTASK,
    ACTOR,
    LOCATION,
    ASLEEP,
    PROBABILITY,
    BENEFIT,
    COST,
    REWARD,
    OBSERVED_REWARD,
    ORACLE_ACTOR,
    ORACLE_REWARD,
    REGRET,
    CUM_REGRET,
)


def column_order(columns: Iterable[str]) -> list[str]:
    """A ledger's columns in file order: the base columns first, then any other (context,
    task-mode) in the order given; names starting with ``_`` are not columns."""
    extra = [k for k in columns if k not in BASE_COLUMNS and not k.startswith("_")]
    return [c for c in BASE_COLUMNS if c in columns] + extra


#: prefix of a shared-context column (``z_season``), one per ``context.shared`` feature
SHARED_PREFIX = "z_"
#: prefix of the chosen actor's context column (``x_stress``), one per ``context.actor``
ACTOR_PREFIX = "x_"


def shared_column(feature: str) -> str:
    return SHARED_PREFIX + feature


def actor_column(feature: str) -> str:
    return ACTOR_PREFIX + feature


#: the columns a warm-start prior ledger needs, besides the context columns of the
#: scenario that reads it
PRIOR_COLUMNS = (SUBTASK, ACTOR, OBSERVED_REWARD)


def is_context_column(name: str) -> bool:
    return name.startswith((SHARED_PREFIX, ACTOR_PREFIX))


REQUEST_HOURS = "request_hours"
START_HOURS = "start_hours"
END_HOURS = "end_hours"
WAIT_HOURS = "wait_hours"
HELP_HOURS = "help_hours"
DELAY_HOURS = "delay_hours"
#: the columns a task-mode ledger (``failures.mode: tasks``) adds after the context, in order
TASK_COLUMNS = (REQUEST_HOURS, START_HOURS, END_HOURS, WAIT_HOURS, HELP_HOURS, DELAY_HOURS)

#: each column's type as docs/ledger.md states it; context columns are floats
COLUMN_TYPES: dict[str, str] = {
    RUN: "int",
    SEED: "int",
    POLICY: "str",
    EVENT: "int",
    TICK: "float",
    HOURS: "float",
    ROBOT: "str",
    SUBTASK: "str",
    ACTOR: "str",
    LOCATION: "str",
    ASLEEP: "bool",
    PROBABILITY: "float",
    BENEFIT: "float",
    COST: "float",
    REWARD: "float",
    OBSERVED_REWARD: "float",
    ORACLE_ACTOR: "str",
    ORACLE_REWARD: "float",
    REGRET: "float",
    CUM_REGRET: "float",
    **dict.fromkeys(TASK_COLUMNS, "float"),
}

#: the text columns: a handful of distinct values over millions of rows, so readers
#: hold them as pandas categories
CATEGORY_COLUMNS = tuple(c for c, t in COLUMN_TYPES.items() if t == "str")
#: the integer columns and the dtype a reader holds each in
INT_DTYPES = {RUN: "int32", EVENT: "int32", SEED: "int64"}
#: a CSV ledger's floats are rounded to this many significant digits (``ledger.csvtext``)
SIGNIFICANT_DIGITS = 10
#: the trace's floats, written by pandas (``DataFrame.to_csv(float_format=...)``)
FLOAT_FORMAT = "%.10g"
#: the ledger's format, in ``LEDGER_RECORD_FILE`` (``format_version``): 1 (no field) the
#: ``%.10g`` text and single-file Parquet of 74641ee and before, whose record holds sizes;
#: 2 pyarrow's CSV text and the Parquet dataset folder, whose record holds every file's
#: sha256, size and rows
LEDGER_FORMAT_VERSION = 2

# --------------------------------------------------------------------------- other files

#: trace.csv: the actor's kind (crew, ground) beside its name
KIND = "kind"
TRACE_CATEGORY_COLUMNS = (ACTOR, KIND, LOCATION)
#: sweep.csv: the cell's folder name, then the swept fields, then these counts
CELL = "cell"
N_ACTORS = "n_actors"
N_CREW = "n_crew"
N_GROUND = "n_ground"
N_SUBTASKS = "n_subtasks"
SWEEP_COUNT_COLUMNS = (N_ACTORS, N_CREW, N_GROUND, N_SUBTASKS)
#: sweep.csv after its analysis: the first of the result columns (the primary metric's
#: name, ``analysis.regimes``); the study's index of cells is every column before it
SWEEP_RESULT_START = "primary"
#: a sampled sweep's first-order sensitivity indices (analysis.regimes.sensitivity_table)
SENSITIVITY_FILE = "sensitivity.csv"
#: sweep.csv's ``winner`` where the best policy and the second best cannot be told apart
TIE = "tie"
#: failed_runs.csv: the run and its error message (JSON text), one row per failed run
ERROR = "error"
FAILED_RUNS_COLUMNS = (RUN, ERROR)

# --------------------------------------------------------------------------- tasks.csv

#: task mode only: the work each robot completed, one row per run, policy and robot
COMPLETIONS_FILE = "tasks.csv"
SUBTASKS_DONE = "subtasks_done"
TASKS_DONE = "tasks_done"
GOALS_DONE = "goals_done"
#: tasks.csv's columns, in file order (docs/ledger.md, "Work completed")
COMPLETION_COLUMNS = (RUN, POLICY, ROBOT, SUBTASKS_DONE, TASKS_DONE, GOALS_DONE)
COMPLETION_TYPES: dict[str, str] = {
    RUN: "int",
    POLICY: "str",
    ROBOT: "str",
    SUBTASKS_DONE: "int",
    TASKS_DONE: "int",
    GOALS_DONE: "int",
}

# --------------------------------------------------------------------------- statistics files

#: paired.csv: each policy against the reference, per metric (``analysis.paired``)
PAIRED_FILE = "paired.csv"
#: the self-contained HTML page of a result folder (a sweep: an index of its cells' pages)
REPORT_FILE = "report.html"
PAIRED_COLUMNS = (
    "policy",
    "reference",
    "metric",  # final_cum_regret, total_reward or (task mode) tasks_completed, per run
    # each policy's rows start with analysis.primary's metric
    "runs",  # runs paired (both policies have the run)
    "mean_diff",  # mean over runs of policy - reference
    "ci_low",  # two-sided 95% t interval of mean_diff
    "ci_high",
    "share_lower",  # share of runs where the policy's value is below the reference's
    "wilcoxon_p",  # Wilcoxon signed-rank p (NaN when every difference is 0)
    "note",  # "identical" when every difference is 0, else empty
)
#: runs.csv: one row per policy and run, the table an analyst's own tests start from
#: (``analysis.tables.runs_table``); the task-mode columns only in task mode, and the
#: completion columns only where tasks.csv is recorded and checks
RUNS_FILE = "runs.csv"
RUNS_COLUMNS = (
    "policy",
    "run",
    "events",  # requests the policy decided in the run
    "final_regret",  # the run's cumulative regret at its last event
    "total_reward",  # the run's summed reward
    "regret_per_event",  # final_regret / events
    "reward_per_event",  # total_reward / events
)
RUNS_TASK_COLUMNS = (
    "regret_per_hour",  # final_regret / the mission's hours
    "idle_hours",  # robots' time from request to resumption, summed over the run's requests
    "wait_hours",
    "help_hours",
    "delay_hours",
    "earth_share",  # share of the run's requests given to ground controllers
)
RUNS_COMPLETION_COLUMNS = ("subtasks_completed", "tasks_completed", "goals_completed")
#: ``output.keep: runs``: runs.csv is the folder's recorded ledger (no per-event one),
#: each row summed by its worker (``analysis.runs.per_run``); after ``RUNS_COLUMNS``
#: it holds the two sums the summary pools that they do not give back
RUNS_KEPT_COLUMNS = (
    "regret_sum",  # the run's summed regret (final_regret, summed in event order)
    "asleep_sum",  # the run's events whose chosen actor was asleep
)
#: what ``analyze`` and ``report.html`` say instead of the per-event statistics and
#: figures of a folder that kept runs only
RUNS_ONLY_NOTE = (
    "output.keep: runs: no per-event ledger is kept, so the per-event statistics and "
    "figures (cumulative regret curves, the crossover, the per-event ANOVA, the single "
    "run's figures and timeline) are skipped; every per-run statistic comes from runs.csv"
)


def runs_only(folder: Path) -> bool:
    """Whether ``folder`` kept runs only (``output.keep: runs``): no per-event ledger,
    and a record whose ledger is runs.csv."""
    import json

    folder = Path(folder)
    if ledger_in(folder) is not None or not (folder / RUNS_FILE).is_file():
        return False
    try:
        record = json.loads((folder / LEDGER_RECORD_FILE).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and record.get("ledger") == RUNS_FILE


#: anova.csv: one row per unit of observation (``run``, ``event``)
ANOVA_FILE = "anova.csv"
ANOVA_COLUMNS = ("unit", "f", "df_between", "df_within", "p", "eta_squared", "n_groups", "n_obs")
#: compare.csv: ``mission-sim compare``'s table, one row per policy and metric
COMPARE_FILE = "compare.csv"
