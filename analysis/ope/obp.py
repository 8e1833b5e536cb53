"""A ledger in Open Bandit Pipeline's ``bandit_feedback`` layout, and back.

OBP (Saito et al., 2021) takes logged bandit data as a dict of arrays; its
estimators (``obp.ope.InverseProbabilityWeighting`` and friends) read ``action``,
``reward``, ``pscore`` and ``position`` from it, its regression models ``context``
and ``action_context``. One ledger policy's rows map to it as follows:

    n_rounds        rows of that policy (every run, in ledger order)
    n_actions       the actors
    action          the actor's index (actor names in ``action_names``)
    reward          ``reward`` (the expected reward; equal to ``observed_reward`` without noise)
    pscore          ``probability``
    position        0 (one slot per round)
    context         ``z_*`` columns, then a one-hot of the subtask type; with
                    ``actor_contexts`` (R*E, A, d) every actor's context flattened after them
    action_context  one-hot actor identity (A, A)

Extra keys OBP ignores carry what a round trip needs: ``run``, ``event``,
``action_names``, ``subtask``, ``subtask_names``, ``context_names``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pandas as pd

from ledger.contract import (
    ACTOR,
    EVENT,
    POLICY,
    PROBABILITY,
    REWARD,
    RUN,
    SHARED_PREFIX,
    SUBTASK,
)


def to_obp(
    ledger: pd.DataFrame,
    policy: str | None = None,
    actor_names: list[str] | None = None,
    subtask_names: list[str] | None = None,
    actor_contexts: np.ndarray | None = None,
) -> dict[str, Any]:
    """The ``bandit_feedback`` dict of one policy's rows of ``ledger``.

    ``policy`` may be left out when the ledger holds one policy. Actor and subtask
    names default to their order of first appearance (pass the scenario's order to
    keep its indices).
    """
    if POLICY in ledger.columns:
        labels = list(pd.unique(ledger[POLICY].astype(str)))
        if policy is None:
            if len(labels) != 1:
                raise ValueError(
                    f"the ledger holds policies {', '.join(labels)}: name one (policy=...)"
                )
            policy = labels[0]
        rows = ledger[ledger[POLICY].astype(str) == policy]
        if rows.empty:
            raise ValueError(f"no rows of policy {policy!r} (the ledger has {', '.join(labels)})")
    else:
        rows = ledger
    actors = actor_names or list(pd.unique(rows[ACTOR].astype(str)))
    subtasks = subtask_names or list(pd.unique(rows[SUBTASK].astype(str)))
    action = _indices(rows[ACTOR].astype(str), actors, "actor")
    subtask = _indices(rows[SUBTASK].astype(str), subtasks, "subtask")
    shared = [c for c in rows.columns if c.startswith(SHARED_PREFIX)]
    parts = [rows[shared].to_numpy(dtype=float), np.eye(len(subtasks))[subtask]]
    names = shared + [f"subtask={s}" for s in subtasks]
    if actor_contexts is not None:
        if len(actor_contexts) != len(rows):
            raise ValueError(
                f"actor_contexts has {len(actor_contexts)} rows for {len(rows)} ledger rows"
            )
        parts.append(actor_contexts.reshape(len(rows), -1))
        d = actor_contexts.shape[-1]
        names += [f"{a}:{k}" for a in actors for k in range(d)]
    n = len(rows)
    return {
        "n_rounds": n,
        "n_actions": len(actors),
        "action": action,
        "reward": rows[REWARD].to_numpy(dtype=float),
        "pscore": rows[PROBABILITY].to_numpy(dtype=float),
        "position": np.zeros(n, dtype=int),
        "context": np.concatenate(parts, axis=1),
        "action_context": np.eye(len(actors)),
        "run": rows[RUN].to_numpy(dtype=np.int64) if RUN in rows else np.zeros(n, np.int64),
        "event": rows[EVENT].to_numpy(dtype=np.int64) if EVENT in rows else np.arange(n),
        "action_names": actors,
        "subtask": subtask,
        "subtask_names": subtasks,
        "context_names": names,
        "policy": policy,
    }


def from_obp(feedback: dict[str, Any]) -> pd.DataFrame:
    """The ledger columns ``to_obp`` read, rebuilt from its dict (a round trip)."""
    actors = np.asarray(feedback["action_names"], dtype=object)
    subtasks = np.asarray(feedback["subtask_names"], dtype=object)
    names = feedback["context_names"]
    shared = [c for c in names if c.startswith(SHARED_PREFIX)]
    frame = pd.DataFrame(
        {
            RUN: feedback["run"],
            POLICY: feedback.get("policy") or "",
            EVENT: feedback["event"],
            SUBTASK: subtasks[feedback["subtask"]],
            ACTOR: actors[feedback["action"]],
            PROBABILITY: feedback["pscore"],
            REWARD: feedback["reward"],
        }
    )
    for c in shared:
        frame[c] = feedback["context"][:, names.index(c)]
    return frame


def _indices(values: pd.Series, names: list[str], what: str) -> np.ndarray:
    index = {name: i for i, name in enumerate(names)}
    unknown = sorted(set(values) - set(index))
    if unknown:
        raise ValueError(f"{what}(s) {', '.join(unknown)} not among {', '.join(names)}")
    return values.map(index).to_numpy(dtype=np.int64)
