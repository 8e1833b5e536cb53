"""Warm start: a prior ledger's rows (``prior:`` in a scenario) as ``LoggedRows``.

Policies do not read files, so the simulator reads a prior ledger here and hands its
rows to the policy. A prior may be a CSV ledger (``.csv``, ``.csv.gz``), a Parquet
dataset folder or a single Parquet file (format version 1), or a study folder holding
either: every format this version or 74641ee wrote.
"""

from __future__ import annotations

import csv
import gzip
import os
from pathlib import Path
from typing import IO

import numpy as np

from ledger.contract import (
    ACTOR,
    EVENT,
    HOURS,
    OBSERVED_REWARD,
    PRIOR_COLUMNS,
    PROBABILITY,
    SUBTASK,
    actor_column,
    is_parquet,
    ledger_in,
    shared_column,
)
from policies.base import Setting
from policies.warmstart import LoggedRows, PriorSpec


def read_prior(prior: PriorSpec, setting: Setting) -> list[LoggedRows]:
    """The rows of the ledger(s) ``prior`` (a path, a sequence of paths, or None).

    Raises:
        ValueError: a required column is missing or a value is not a number (the
            message names the file, the line and the column).
    """
    if prior is None:
        return []
    paths = [prior] if isinstance(prior, str | os.PathLike) else prior
    out = []
    for p in paths:
        path = _ledger_in(Path(p))
        out.append(
            _read_parquet(path, setting) if is_parquet(path) else _read_logged(path, setting)
        )
    return out


def hand_prior(selector: object, setting: Setting) -> None:
    """Read the ledger(s) of ``selector.prior``, if any, and hand their rows to it.

    Policies do not read files (the column names are stated in ``ledger.contract``,
    which ``policies`` may not import), so the engine calls this before ``bind``.
    """
    prior = getattr(selector, "prior", None)
    if prior is not None:
        selector.hand_prior(read_prior(prior, setting))


def _ledger_in(path: Path) -> Path:
    """A study folder's ledger, or ``path`` itself (a ledger file or dataset folder)."""
    if path.is_dir() and not is_parquet(path):
        return ledger_in(path) or path
    return path


def _open_text(path: Path) -> IO[str]:
    # the simulator writes ledger.csv.gz when output.compress is true
    if path.suffix == ".gz":
        return gzip.open(path, "rt", newline="")
    return open(path, newline="")


def _number(value: str, path: Path, line: int, column: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{path}: row at line {line}: column {column!r} is not a number: {value!r}"
        ) from None


def _read_logged(path: Path, setting: Setting) -> LoggedRows:
    z_cols = [shared_column(f) for f in setting.shared_features]
    x_cols = [actor_column(f) for f in setting.actor_features]
    subtasks: list[str] = []
    actors: list[str] = []
    rewards: list[float] = []
    shared: list[list[float]] = []
    chosen: list[list[float]] = []
    probabilities: list[float] = []
    events: list[int] = []
    hours: list[float] = []
    with _open_text(path) as fh:
        reader = csv.DictReader(fh)
        header = set(reader.fieldnames or ())
        needed = [*PRIOR_COLUMNS, *z_cols, *x_cols]
        missing = [c for c in needed if c not in header]
        if missing:
            raise ValueError(f"{path}: ledger lacks the column(s) {', '.join(missing)}")
        for row in reader:
            line = reader.line_num
            subtasks.append(row[SUBTASK])
            actors.append(row[ACTOR])
            shared.append([_number(row[c], path, line, c) for c in z_cols])
            chosen.append([_number(row[c], path, line, c) for c in x_cols])
            rewards.append(_number(row[OBSERVED_REWARD], path, line, OBSERVED_REWARD))
            probability = row.get(PROBABILITY)
            probabilities.append(
                1.0 if probability in (None, "") else _number(probability, path, line, PROBABILITY)
            )
            event = row.get(EVENT)
            events.append(int(_number(event, path, line, EVENT)) if event else 0)
            hour = row.get(HOURS)
            hours.append(_number(hour, path, line, HOURS) if hour else 0.0)
    k, d = len(z_cols), len(x_cols)
    return LoggedRows(
        subtask=subtasks,
        actor=actors,
        observed_reward=rewards,
        shared=np.array(shared, dtype=float).reshape(len(shared), k),
        chosen_context=np.array(chosen, dtype=float).reshape(len(chosen), d),
        probability=probabilities,
        event=events,
        hours=hours,
        source=str(path),
    )


def _read_parquet(path: Path, setting: Setting) -> LoggedRows:
    """A Parquet ledger's rows for warm start (``read_prior`` for ``.parquet``).

    Raises:
        ValueError: a required column is missing or not numeric (names the file).
    """
    from ledger import parquet

    z_cols = [shared_column(f) for f in setting.shared_features]
    x_cols = [actor_column(f) for f in setting.actor_features]
    try:
        schema = parquet.read_schema(path)
    except Exception as exc:
        raise ValueError(f"{path}: not a readable Parquet ledger ({exc})") from None
    header = set(schema.names)
    needed = [*PRIOR_COLUMNS, *z_cols, *x_cols]
    missing = [c for c in needed if c not in header]
    if missing:
        raise ValueError(f"{path}: ledger lacks the column(s) {', '.join(missing)}")
    optional = [c for c in (PROBABILITY, EVENT, HOURS) if c in header]
    frame = parquet.read_table(path, columns=[*needed, *optional]).to_pandas()
    for c in [*z_cols, *x_cols, OBSERVED_REWARD, *optional]:
        if frame[c].dtype.kind not in "fiub":
            raise ValueError(f"{path}: column {c!r} is not a number ({frame[c].dtype})")
    n = len(frame)

    def numbers(cols: list[str]) -> np.ndarray:
        return frame[cols].to_numpy(dtype=float).reshape(n, len(cols))

    return LoggedRows(
        subtask=frame[SUBTASK].astype(str).tolist(),
        actor=frame[ACTOR].astype(str).tolist(),
        observed_reward=frame[OBSERVED_REWARD].astype(float).tolist(),
        shared=numbers(z_cols),
        chosen_context=numbers(x_cols),
        probability=(
            frame[PROBABILITY].astype(float).tolist() if PROBABILITY in frame else [1.0] * n
        ),
        event=(frame[EVENT].astype(int).tolist() if EVENT in frame else [0] * n),
        hours=(frame[HOURS].astype(float).tolist() if HOURS in frame else [0.0] * n),
        source=str(path),
    )
