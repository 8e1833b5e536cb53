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
from mission.engine.model import EventArrays, RequestModel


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

    ``records`` are the kernel's, each ``(n,)`` (``context`` ``(n, d)``); ``extra``
    are columns of the engine's own, written after the context columns.
    """

    ticks: np.ndarray
    robots: np.ndarray
    types: np.ndarray
    tape: EventArrays
    records: dict[str, np.ndarray]
    extra: dict[str, np.ndarray] = field(default_factory=dict)


def assemble(
    scenario: Scenario, model: RequestModel, run: int, seed: int, policies: list[PolicyRows]
) -> dict:
    """Columnar ledger rows of one run, policies in scenario order."""
    hpt = scenario.clock.hours_per_tick
    parts: dict[str, list[np.ndarray]] = {}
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
            LOCATION: rows.tape.codes[np.arange(n), actor],
            ASLEEP: rows.tape.asleep[np.arange(n), actor],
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
        z = rows.tape.policy_z
        for k, name in enumerate(scenario.context.shared):
            cols[shared_column(name)] = z[:, k]
        ctx = np.asarray(r["context"]).reshape(n, len(model.actor_features))
        for k, name in enumerate(model.actor_features):
            cols[actor_column(name)] = ctx[:, k]
        cols.update(rows.extra)
        for key, value in cols.items():
            parts.setdefault(key, []).append(value)
    out: dict = {k: np.concatenate(v) for k, v in parts.items()}
    out["_labels"] = {
        POLICY: scenario.policy_labels,
        ROBOT: tuple(scenario.failures.robots),
        SUBTASK: scenario.subtask_names,
        ACTOR: scenario.actor_names,
        ORACLE_ACTOR: scenario.actor_names,
        LOCATION: LOCATIONS,
    }
    return out


def trace(scenario: Scenario, run: int, ticks: np.ndarray, tape: EventArrays) -> dict:
    """Every actor's state at every request of ``tape`` (for the actor-trace figure)."""
    n, A = tape.codes.shape
    ticks = np.asarray(ticks, dtype=float)
    return {
        RUN: np.full(n * A, run),
        TICK: np.repeat(ticks, A),
        HOURS: np.repeat(ticks * scenario.clock.hours_per_tick, A),
        ACTOR: np.tile(np.arange(A), n),
        LOCATION: tape.codes.reshape(-1),
        "time_awake": tape.state[:, :, 0].reshape(-1),
        "time_in_location": tape.state[:, :, 1].reshape(-1),
        "time_since_food": tape.state[:, :, 2].reshape(-1),
        "stress": tape.state[:, :, 3].reshape(-1),
    }
