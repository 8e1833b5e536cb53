"""One run's ledger and trace columns, from each policy's records (see ``mission.ledger``)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mission.actors import LOCATIONS
from mission.config import Scenario
from mission.engine.model import EventArrays, RequestModel


@dataclass(frozen=True)
class RunResult:
    """One run's ledger rows in columnar form (see ``mission.ledger``)."""

    run: int
    seed: int
    columns: dict[str, np.ndarray]
    trace: dict[str, np.ndarray] | None = None

    @property
    def n_rows(self) -> int:
        return len(self.columns["event"])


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
            "run": np.full(n, run, dtype=np.int64),
            "seed": np.full(n, seed, dtype=np.int64),
            "policy": np.full(n, p, dtype=np.int64),
            "event": events,
            "tick": ticks,
            "hours": ticks * hpt,
            "robot": np.asarray(rows.robots, dtype=np.int64),
            "subtask": np.asarray(rows.types, dtype=np.int64),
            "actor": actor,
            "location": rows.tape.codes[np.arange(n), actor],
            "asleep": rows.tape.asleep[np.arange(n), actor],
            "probability": np.asarray(r["probability"], dtype=float),
            "benefit": np.asarray(r["benefit"], dtype=float),
            "cost": np.asarray(r["cost"], dtype=float),
            "reward": reward,
            "observed_reward": np.asarray(r["observed_reward"], dtype=float),
            "oracle_actor": np.asarray(r["oracle_actor"], dtype=np.int64),
            "oracle_reward": oracle_reward,
            "regret": regret,
            "cum_regret": np.cumsum(regret),
        }
        z = rows.tape.policy_z
        for k, name in enumerate(scenario.context.shared):
            cols[f"z_{name}"] = z[:, k]
        ctx = np.asarray(r["context"]).reshape(n, len(model.actor_features))
        for k, name in enumerate(model.actor_features):
            cols[f"x_{name}"] = ctx[:, k]
        cols.update(rows.extra)
        for key, value in cols.items():
            parts.setdefault(key, []).append(value)
    out: dict = {k: np.concatenate(v) for k, v in parts.items()}
    out["_labels"] = {
        "policy": scenario.policy_labels,
        "robot": tuple(scenario.failures.robots),
        "subtask": scenario.subtask_names,
        "actor": scenario.actor_names,
        "oracle_actor": scenario.actor_names,
        "location": LOCATIONS,
    }
    return out


def trace(scenario: Scenario, run: int, ticks: np.ndarray, tape: EventArrays) -> dict:
    """Every actor's state at every request of ``tape`` (for the actor-trace figure)."""
    n, A = tape.codes.shape
    ticks = np.asarray(ticks, dtype=float)
    return {
        "run": np.full(n * A, run),
        "tick": np.repeat(ticks, A),
        "hours": np.repeat(ticks * scenario.clock.hours_per_tick, A),
        "actor": np.tile(np.arange(A), n),
        "location": tape.codes.reshape(-1),
        "time_awake": tape.state[:, :, 0].reshape(-1),
        "time_in_location": tape.state[:, :, 1].reshape(-1),
        "time_since_food": tape.state[:, :, 2].reshape(-1),
        "stress": tape.state[:, :, 3].reshape(-1),
    }
