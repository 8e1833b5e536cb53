"""One run's ledger and trace columns, from each policy's records (see ``mission.run_frames``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ledger.contract import (
    ACTOR,
    ASLEEP,
    BENEFIT,
    COST,
    CUM_REGRET,
    EVENT,
    HOURS,
    LOCATION,
    OBSERVED_REWARD,
    ORACLE_ACTOR,
    ORACLE_REWARD,
    POLICY,
    PROBABILITY,
    REGRET,
    REWARD,
    ROBOT,
    RUN,
    SEED,
    SUBTASK,
    TICK,
    actor_column,
    shared_column,
)
from mission.actors import LOCATIONS
from mission.config import Scenario
from mission.engine.model import RequestModel


@dataclass(frozen=True)
class RunResult:
    """One run's ledger rows in columnar form (see ``mission.run_frames``)."""

    run: int
    seed: int
    columns: dict[str, np.ndarray]
    trace: dict[str, np.ndarray] | None = None
    #: task mode: (policy label, robot, subtasks, tasks, goals completed) per policy
    #: and robot, the run's rows of ``tasks.csv``; None in study mode
    completions: tuple[tuple[str, str, int, int, int], ...] | None = None

    @property
    def n_rows(self) -> int:
        return len(self.columns[EVENT])


@dataclass(frozen=True)
class PolicyRows:
    """One policy's decisions in one run and the ``n`` requests they answered.

    ``codes``, ``asleep`` ``(n, A)`` and ``policy_z`` ``(n, k)`` are the requests'
    (``EventArrays``): all of the tape that the rows read, so that the rest of it
    (most of its bytes) can be dropped before they are assembled. ``state``
    ``(n, A, 4)``: the actors' features, for the trace (None where none is drawn).
    ``records`` are the kernel's, each ``(n,)`` (``context`` ``(n, d)``); ``extra``
    are columns of the engine's own, written after the context columns.
    """

    ticks: np.ndarray
    robots: np.ndarray
    types: np.ndarray
    codes: np.ndarray
    asleep: np.ndarray
    policy_z: np.ndarray
    records: dict[str, np.ndarray]
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    state: np.ndarray | None = None


def assemble(
    scenario: Scenario, model: RequestModel, run: int, seed: int, policies: list[PolicyRows]
) -> dict:
    """Columnar ledger rows of one run, policies in scenario order.

    One policy's columns are the run's as they are (many are its records, not
    copies); several policies' are written into the run's columns one policy at a
    time, so that only one policy's temporaries exist beside them.
    """
    hpt = scenario.clock.hours_per_tick
    out: dict = {}
    total = sum(len(rows.records["event"]) for rows in policies)
    offset = 0
    for p, rows in enumerate(policies):
        r = rows.records
        events = np.asarray(r["event"], dtype=np.int64)
        actor = np.asarray(r["actor"], dtype=np.int64)
        reward = np.asarray(r["reward"], dtype=float)
        oracle_reward = np.asarray(r["oracle_reward"], dtype=float)
        regret = oracle_reward - reward
        n = len(events)
        ticks = np.asarray(rows.ticks, dtype=float)
        cols = {
            RUN: np.full(n, run, dtype=np.int64),
            SEED: np.full(n, seed, dtype=np.int64),
            POLICY: np.full(n, p, dtype=np.int64),
            EVENT: events,
            TICK: ticks,
            HOURS: ticks * hpt,
            ROBOT: np.asarray(rows.robots, dtype=np.int64),
            SUBTASK: np.asarray(rows.types, dtype=np.int64),
            ACTOR: actor,
            LOCATION: rows.codes[np.arange(n), actor],
            ASLEEP: rows.asleep[np.arange(n), actor],
            PROBABILITY: np.asarray(r["probability"], dtype=float),
            BENEFIT: np.asarray(r["benefit"], dtype=float),
            COST: np.asarray(r["cost"], dtype=float),
            REWARD: reward,
            OBSERVED_REWARD: np.asarray(r["observed_reward"], dtype=float),
            ORACLE_ACTOR: np.asarray(r["oracle_actor"], dtype=np.int64),
            ORACLE_REWARD: oracle_reward,
            REGRET: regret,
            CUM_REGRET: np.cumsum(regret),
        }
        z = rows.policy_z
        for k, name in enumerate(scenario.context.shared):
            cols[shared_column(name)] = z[:, k]
        ctx = np.asarray(r["context"]).reshape(n, len(model.actor_features))
        for k, name in enumerate(model.actor_features):
            cols[actor_column(name)] = ctx[:, k]
        cols.update(rows.extra)
        if len(policies) == 1:
            out.update(cols)
            break
        for key, value in cols.items():
            column = out.get(key)
            if column is None:
                column = np.empty((total, *value.shape[1:]), dtype=value.dtype)
            elif column.dtype != value.dtype:  # as np.concatenate would promote them
                column = column.astype(np.result_type(column, value))
            out[key] = column
            column[offset : offset + n] = value
        offset += n
        del cols
    out["_labels"] = {
        POLICY: scenario.policy_labels,
        ROBOT: tuple(scenario.failures.robots),
        SUBTASK: scenario.subtask_names,
        ACTOR: scenario.actor_names,
        ORACLE_ACTOR: scenario.actor_names,
        LOCATION: LOCATIONS,
    }
    return out


def trace(scenario: Scenario, run: int, rows: PolicyRows) -> dict:
    """Every actor's state at every request of ``rows`` (for the actor-trace figure)."""
    n, A = rows.codes.shape
    ticks = np.asarray(rows.ticks, dtype=float)
    state = rows.state
    return {
        RUN: np.full(n * A, run),
        TICK: np.repeat(ticks, A),
        HOURS: np.repeat(ticks * scenario.clock.hours_per_tick, A),
        ACTOR: np.tile(np.arange(A), n),
        LOCATION: rows.codes.reshape(-1),
        "time_awake": state[:, :, 0].reshape(-1),
        "time_in_location": state[:, :, 1].reshape(-1),
        "time_since_food": state[:, :, 2].reshape(-1),
        "stress": state[:, :, 3].reshape(-1),
    }
