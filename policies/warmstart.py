"""Warm start: prime a learning policy from a logged ledger before a run.

A learning policy accepts ``prior`` (a path to a ledger CSV, a list of such paths,
or ``None``). ``bind`` then replays every row of those ledgers, in file order,
through the policy's own ``update`` before the first request of the run, so a
primed policy is in exactly the state it would have reached had it observed those
rows online.

The ledger columns used (docs/ledger.md) are ``subtask`` and ``actor`` (names,
mapped to indices through the ``Setting``), ``observed_reward`` (the reward the
logging policy was told), ``z_<name>`` for every ``Setting.shared_features`` and
``x_<name>`` for every ``Setting.actor_features`` (the chosen actor's context
row). ``probability``, ``event`` and ``hours`` are passed on when present.

A ledger row holds only the chosen actor's context, so the replayed ``Request``
has that row filled and every other row of ``contexts`` set to zero, and its
``available`` mask marks only the chosen actor. Consequently ``update``
implementations of learning policies must read only ``request.contexts[actor]``
(and ``request.z``), never the other rows; the policies in this package do so.
Every row of the file is replayed, whatever its ``run`` or ``policy``: filter the
ledger beforehand to learn from a subset.
"""

from __future__ import annotations

import csv
import gzip
import os
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np

from policies.base import BaseSelector, Decision, Request, Setting

PriorSpec = str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None


def _paths(prior: PriorSpec) -> list[Path]:
    if prior is None:
        return []
    if isinstance(prior, str | os.PathLike):
        return [Path(prior)]
    return [Path(p) for p in prior]


def _open(path: Path) -> IO[str]:
    # the simulator writes ledger.csv.gz when output.compress is true
    if path.suffix == ".gz":
        return gzip.open(path, "rt", newline="")
    return open(path, newline="")


def _float(value: str, path: Path, line: int, column: str) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise ValueError(
            f"{path}: row at line {line}: column {column!r} is not a number: {value!r}"
        ) from None


def ledger_requests(
    prior: PriorSpec, setting: Setting
) -> Iterator[tuple[Request, Decision, float]]:
    """The rows of the ledger(s) ``prior`` as ``(request, decision, reward)`` triples.

    Args:
        prior: a ledger path, a sequence of paths (replayed in order) or ``None``.
        setting: the setting the policy is bound to; names in the ledger are mapped
            to indices through it.

    Raises:
        ValueError: a required column is missing, a value is not a number, or a
            row names a subtask or actor that is not in ``setting`` (the message
            names the file, the line and the value).
    """
    subtask_index = {name: j for j, name in enumerate(setting.subtask_names)}
    actor_index = {name: a for a, name in enumerate(setting.actor_names)}
    z_cols = [f"z_{name}" for name in setting.shared_features]
    x_cols = [f"x_{name}" for name in setting.actor_features]
    n, d = setting.n_actors, len(setting.actor_features)
    for path in _paths(prior):
        with _open(path) as fh:
            reader = csv.DictReader(fh)
            header = set(reader.fieldnames or ())
            missing = [
                c
                for c in ["subtask", "actor", "observed_reward", *z_cols, *x_cols]
                if c not in header
            ]
            if missing:
                raise ValueError(f"{path}: ledger lacks the column(s) {', '.join(missing)}")
            for row in reader:
                line = reader.line_num
                subtask = subtask_index.get(row["subtask"])
                if subtask is None:
                    raise ValueError(
                        f"{path}: row at line {line}: subtask {row['subtask']!r} is not in "
                        f"this setting (known: {', '.join(setting.subtask_names)})"
                    )
                actor = actor_index.get(row["actor"])
                if actor is None:
                    raise ValueError(
                        f"{path}: row at line {line}: actor {row['actor']!r} is not in "
                        f"this setting (known: {', '.join(setting.actor_names)})"
                    )
                z = np.array([_float(row[c], path, line, c) for c in z_cols], dtype=float)
                contexts = np.zeros((n, d))
                contexts[actor] = [_float(row[c], path, line, c) for c in x_cols]
                available = np.zeros(n, dtype=bool)
                available[actor] = True
                reward = _float(row["observed_reward"], path, line, "observed_reward")
                probability = 1.0
                if row.get("probability") not in (None, ""):
                    probability = _float(row["probability"], path, line, "probability")
                event = int(_float(row["event"], path, line, "event")) if row.get("event") else 0
                hours = _float(row["hours"], path, line, "hours") if row.get("hours") else 0.0
                request = Request(subtask, z, contexts, available, event=event, hours=hours)
                yield request, Decision(actor, probability), reward


class LearningSelector(BaseSelector):
    """Base class of the learning policies: adds the ``prior`` warm start.

    Subclasses store ``prior`` in ``__init__``, create their state in ``bind`` and
    finish ``bind`` with ``self._warm_start()``.
    """

    prior: PriorSpec = None

    def _warm_start(self) -> None:
        """Replay the ledger(s) named by ``self.prior`` through ``self.update``."""
        for request, decision, reward in ledger_requests(self.prior, self.setting):
            self.update(request, decision, reward)


def with_intercept(contexts: np.ndarray, intercept: bool) -> np.ndarray:
    """The per-arm feature matrix, with a trailing column of ones if ``intercept``."""
    contexts = np.asarray(contexts, dtype=float)
    if not intercept:
        return contexts
    ones = np.ones(contexts.shape[:-1] + (1,))
    return np.concatenate([contexts, ones], axis=-1)
