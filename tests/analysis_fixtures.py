"""Synthetic ledgers, traces and result folders for the analysis tests.

They follow the columns of docs/ledger.md so that the analysis is tested against
the documented format, not against the simulator.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

ACTORS = ("Hab-1", "EVA-1", "Earth-1", "Earth-2")
LOCATIONS = {"Hab-1": "habitat", "EVA-1": "eva", "Earth-1": "on_duty", "Earth-2": "off_duty"}
SUBTASKS = ("navigate", "manipulate", "handle_sample")


def mean_regret(policy: str, event: np.ndarray, scale: float = 15.0) -> np.ndarray:
    """Per-event expected regret: LinUCB learns (decays), static policies do not."""
    if policy == "linucb_hybrid":
        return 0.02 + np.exp(-event / scale)
    if policy == "informed_static":
        return np.full(event.shape, 0.25)
    if policy == "random":
        return np.full(event.shape, 0.8)
    return np.full(event.shape, 0.5)


def make_ledger(
    runs: int = 6,
    events: int = 200,
    policies: tuple[str, ...] = ("random", "informed_static", "linucb_hybrid"),
    seed: int = 0,
    scale: float = 15.0,
    noise: float = 0.05,
    asleep_p: float = 0.1,
) -> pd.DataFrame:
    """A full-column ledger ordered by run, policy, event (docs/ledger.md)."""
    rng = np.random.default_rng(seed)
    frames = []
    for run in range(runs):
        for policy in policies:
            ev = np.arange(events)
            regret = np.clip(mean_regret(policy, ev, scale) + rng.normal(0, noise, events), 0, None)
            asleep = rng.random(events) < asleep_p
            actor = rng.choice(ACTORS, events)
            oracle_reward = 1.0 + rng.random(events)
            reward = oracle_reward - regret
            cost = rng.uniform(1, 10, events) + 100 * asleep
            frames.append(
                pd.DataFrame(
                    {
                        "run": run,
                        "seed": 1000 + run,
                        "policy": policy,
                        "event": ev,
                        "tick": ev.astype(float),
                        "hours": ev * 5 / 60,
                        "robot": "R1",
                        "subtask": rng.choice(SUBTASKS, events),
                        "actor": actor,
                        "location": np.where(asleep, "sleeping", [LOCATIONS[a] for a in actor]),
                        "asleep": asleep,
                        "probability": 1.0,
                        "benefit": reward * cost,
                        "cost": cost,
                        "reward": reward,
                        "observed_reward": reward,
                        "oracle_actor": "Earth-1",
                        "oracle_reward": oracle_reward,
                        "regret": regret,
                        "cum_regret": np.cumsum(regret),
                        "z_season": 0.0,
                        "z_light": 0.5,
                        "x_time_awake": 1.0,
                        "x_time_in_location": 1.0,
                        "x_time_since_food": 1.0,
                        "x_stress": 0.0,
                    }
                )
            )
    return pd.concat(frames, ignore_index=True)


def make_trace(runs: int = 1, hours: float = 24.0) -> pd.DataFrame:
    """Long-format trace: one row per actor per sample, every 30 minutes."""
    rows = []
    t = np.arange(0, hours, 0.5)
    for run in range(runs):
        for actor in ("Hab-1", "Earth-1"):
            crew = actor.startswith("Hab")
            loc = np.where(
                (t % 24.66) < 8,
                "sleeping" if crew else "off_duty",
                "habitat" if crew else "on_duty",
            )
            rows.append(
                pd.DataFrame(
                    {
                        "run": run,
                        "tick": t * 12,
                        "hours": t,
                        "actor": actor,
                        "kind": "crew" if crew else "ground",
                        "location": loc,
                        "time_awake": np.where(np.isin(loc, ["sleeping", "off_duty"]), 0.0, t % 8),
                        "time_in_location": t % 8,
                        "time_since_food": t % 3,
                        "stress": np.abs(np.sin(t)),
                    }
                )
            )
    return pd.concat(rows, ignore_index=True)


def write_ledger(ledger: pd.DataFrame, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    ledger.to_csv(path, index=False, float_format="%.10g")
    return path


def write_study(folder: Path, ledger: pd.DataFrame, trace: pd.DataFrame | None = None) -> Path:
    """A study result folder: ledger.csv (+ trace.csv)."""
    write_ledger(ledger, folder / "ledger.csv")
    (folder / "scenario.resolved.yaml").write_text("name: synthetic\n")
    if trace is not None:
        trace.to_csv(folder / "trace.csv", index=False)
    return folder


def write_sweep(
    folder: Path,
    actors: tuple[int, ...] = (4, 8),
    subtasks: tuple[int, ...] = (3, 5),
    runs: int = 4,
    events: int = 200,
) -> tuple[Path, pd.DataFrame]:
    """A sweep folder over crew counts x subtask counts; learning slows with both."""
    cells = []
    for i, na in enumerate(actors):
        for j, ns in enumerate(subtasks):
            cell = f"cell_{i}_{j}"
            ledger = make_ledger(
                runs=runs, events=events, seed=10 * i + j, scale=2.0 * na + 3.0 * ns
            )
            write_study(folder / cell, ledger)
            cells.append({"cell": cell, "actors.crew": na // 2, "n_actors": na, "n_subtasks": ns})
    index = pd.DataFrame(cells)
    index.to_csv(folder / "sweep.csv", index=False)
    return folder, index


# The sensitivity.yaml grid: mappings and lists, as _write_sweep_index stores them (JSON).
HUMANS = ({}, {"proficiency_cap": 2.0}, {"proficiency_cap": 10.0}, {"proficiency_step": 0.01})
CONTEXTS = (
    ["time_awake", "time_in_location", "time_since_food", "stress"],
    ["time_awake", "time_in_location", "time_since_food", "stress", "proficiency"],
    ["time_awake", "time_in_location", "time_since_food", "stress", "proficiency", "asleep"],
)


def write_value_sweep(
    folder: Path,
    humans: tuple[dict, ...] = HUMANS,
    contexts: tuple[list[str], ...] = CONTEXTS,
    n_actors: tuple[int, ...] = (20,),
    runs: int = 3,
    events: int = 150,
) -> tuple[Path, pd.DataFrame]:
    """A sweep over list and mapping values (and optionally actor counts), subtasks fixed.

    Cell folders get long names like the old slugs of such values, so the analysis
    must not rely on them for labels.
    """
    import json

    cells = []
    k = 0
    for na in n_actors:
        for h in humans:
            for ctx in contexts:
                cell = f"cell_{k}_" + "_".join(ctx)
                ledger = make_ledger(runs=runs, events=events, seed=k, scale=5.0 + k + 0.5 * na)
                write_study(folder / cell, ledger)
                row = {"cell": cell, "humans": json.dumps(h), "context.actor": json.dumps(ctx)}
                row.update({"n_actors": na, "n_crew": na // 2, "n_ground": na - na // 2})
                row["n_subtasks"] = 9
                cells.append(row)
                k += 1
    index = pd.DataFrame(cells)
    index.to_csv(folder / "sweep.csv", index=False)
    return folder, index
