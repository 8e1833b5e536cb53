"""A policy's random stream is keyed by its label: other policies cannot move its rows."""

from __future__ import annotations

import os
import subprocess
import sys
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from conftest import small_scenario

from ledger.csvtext import LedgerFormatter
from mission.engine.choose import run_engine
from mission.world import policy_stream, run_seed
from policies import registry

ROOT = Path(__file__).resolve().parents[1]
NAMES = [n for n in registry.names() if not n.startswith("test_")]

TASK_SETUP = {
    "failures": {"mode": "tasks", "robots": ["R1", "R2"]},
    "subtasks": [
        {"name": s, "duration_minutes": 10.0, "failure_probability": 0.7}
        for s in ("navigate", "manipulate", "handle_sample")
    ],
    "tasks": {"default": {"queue": ["navigate", "manipulate", "handle_sample"]}},
    "clock": {"duration_days": 0.25},
}


def scenario(mode: str, names: list[str]):
    extra = TASK_SETUP if mode == "tasks" else {"clock": {"duration_days": 0.25}}
    return small_scenario(policies=[{"name": n} for n in names], **extra)


def rows_by_policy(text: str) -> dict[str, list[str]]:
    # labels here are plain registry names: field 2 of a row is the policy label
    out: dict[str, list[str]] = {}
    for line in text.splitlines():
        out.setdefault(line.split(",")[2], []).append(line)
    return out


@cache
def ledger_rows(mode: str, names: tuple[str, ...], run: int) -> dict[str, list[str]]:
    return rows_by_policy(
        LedgerFormatter().rows(run_engine(scenario(mode, list(names)), run).columns)
    )


def randomised(name: str) -> bool:
    """Whether the policy's choices depend on its stream (same requests, other stream)."""
    cls = registry.get(name)
    n, steps = 4, 60
    rng = np.random.default_rng(0)
    from policies.base import Request, Setting

    setting = Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0",),
        shared_features=("z0",),
        actor_features=("x0", "x1"),
        knowledge={
            "success_failure_ratio": rng.uniform(0.5, 3.0, size=(n, 1)),
            "informed_table": rng.integers(0, 10, size=(1, n)).astype(float),
        },
    )
    requests = [
        Request(0, rng.normal(size=1), rng.normal(size=(n, 2)), np.ones(n, bool), event=t)
        for t in range(steps)
    ]
    choices = []
    for seed in (1, 2):
        policy = registry.make(name, {})
        assert set(cls.requires) <= set(setting.knowledge)
        policy.bind(setting, np.random.default_rng(seed))
        chosen = []
        for t, request in enumerate(requests):
            decision = policy.select(request)
            policy.update(request, decision, float(np.sin(t + decision.actor)))
            chosen.append(decision.actor)
        choices.append(chosen)
    return choices[0] != choices[1]


def test_the_randomised_policies_are_known():
    """The label-keyed tests below cover every registered policy; these ones draw."""
    assert {"random", "epsilon_greedy", "lints"} <= {n for n in NAMES if randomised(n)}


@pytest.mark.parametrize("mode", ["periodic", "tasks"])
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.slow
def test_a_policy_rows_do_not_depend_on_the_other_policies(mode: str, name: str):
    """Alone, first, last, in the middle: the policy's rows are byte-identical text."""
    others = [n for n in NAMES if n != name]
    alone = ledger_rows(mode, (name,), 1)[name]
    assert alone
    for names in (
        (*others, name),  # after every other policy
        (name, *others[::-1]),  # first, the others reversed
        (*others[:3], name, *others[3:]),  # in the middle
    ):
        rows = ledger_rows(mode, names, 1)
        assert rows[name] == alone, f"{name}'s rows changed with policies {names}"


@pytest.mark.slow
def test_policy_stream_is_the_same_in_every_process():
    """Python's hash() is salted per process; the label's key must not be."""
    code = (
        "from mission.world import policy_stream;"
        "print(policy_stream(5, 'lints \\u00e9').integers(2**62, size=3).tolist())"
    )
    here = policy_stream(5, "lints \u00e9").integers(2**62, size=3).tolist()
    for salt in ("1", "2"):
        env = dict(os.environ, PYTHONHASHSEED=salt, PYTHONPATH=str(ROOT))
        out = subprocess.run(
            [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
        )
        assert out.stdout.strip() == str(here)


def test_policy_streams_differ_by_label_and_by_run():
    seed = run_seed(7, 0)
    draws = {
        (label, s): tuple(policy_stream(s, label).random(4))
        for label in ("random", "lints", "lints2", "Lints")
        for s in (seed, run_seed(7, 1))
    }
    assert len(set(draws.values())) == len(draws)
