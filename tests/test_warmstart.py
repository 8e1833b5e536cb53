"""Warm start from a ledger: primed policies equal policies that learnt online."""

from __future__ import annotations

import csv
import gzip
from pathlib import Path

import numpy as np
import pytest

from ledger.prior import read_prior
from policies import registry
from policies.base import Decision, Request, Setting
from policies.warmstart import ledger_requests

LEARNING = [
    "linucb_hybrid",
    "linucb_disjoint",
    "linucb_discounted",
    "lints",
    "epsilon_greedy",
    "klempucb",
]

SETTING = Setting(
    actor_names=("alice", "bob", "houston", "carol"),
    actor_kinds=("crew", "crew", "ground", "crew"),
    subtask_names=("drill", "navigate", "repair"),
    shared_features=("season", "light"),
    actor_features=("time_awake", "time_in_location", "time_since_food", "stress"),
)

LEDGER_COLUMNS = [
    "run", "seed", "policy", "event", "tick", "hours", "robot", "subtask", "actor",
    "location", "asleep", "probability", "benefit", "cost", "reward", "observed_reward",
    "oracle_actor", "oracle_reward", "regret", "cum_regret",
]  # fmt: skip


def g10(x: float) -> float:
    """A float as the ledger stores it (10 significant digits)."""
    return float(f"{x:.10g}")


def logged_stream(rows: int, seed: int):
    """(request with full contexts, chosen actor, observed reward), values as logged."""
    rng = np.random.default_rng(seed)
    n, k, d = SETTING.n_actors, len(SETTING.shared_features), len(SETTING.actor_features)
    theta = rng.normal(size=(SETTING.n_subtasks, n, d))
    for t in range(rows):
        j = int(rng.integers(SETTING.n_subtasks))
        z = np.array([g10(v) for v in rng.uniform(0, 1, k)])
        X = np.array([[g10(v) for v in row] for row in rng.normal(size=(n, d))])
        actor = int(rng.integers(n))
        reward = g10(X[actor] @ theta[j, actor] + 1.0 + rng.normal(scale=0.1))
        request = Request(j, z, X, np.ones(n, dtype=bool), event=t, hours=0.25 * t)
        yield request, actor, reward


def write_ledger(path: Path, stream, compress: bool = False) -> None:
    columns = LEDGER_COLUMNS + [f"z_{f}" for f in SETTING.shared_features]
    columns += [f"x_{f}" for f in SETTING.actor_features]
    opener = gzip.open if compress else open
    with opener(path, "wt", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        cum = 0.0
        for request, actor, reward in stream:
            cum += 0.1
            row = {
                "run": 0, "seed": 42, "policy": "random", "event": request.event,
                "tick": 3 * request.event, "hours": request.hours, "robot": "r1",
                "subtask": SETTING.subtask_names[request.subtask],
                "actor": SETTING.actor_names[actor], "location": "habitat",
                "asleep": False, "probability": 0.25, "benefit": 1.0, "cost": 2.0,
                "reward": 0.5, "observed_reward": f"{reward:.10g}", "oracle_actor": "bob",
                "oracle_reward": 0.6, "regret": 0.1, "cum_regret": f"{cum:.10g}",
            }  # fmt: skip
            for f, v in zip(SETTING.shared_features, request.z, strict=True):
                row[f"z_{f}"] = f"{v:.10g}"
            for f, v in zip(SETTING.actor_features, request.contexts[actor], strict=True):
                row[f"x_{f}"] = f"{v:.10g}"
            writer.writerow(row)


def primed_policy(name: str, prior):
    """A policy with ``prior`` as the simulator makes it: it reads the rows, hands them in."""
    policy = registry.make(name, {"prior": prior})
    policy.hand_prior(read_prior(prior, SETTING))
    return policy


def probe(seed: int) -> Request:
    rng = np.random.default_rng(seed)
    return Request(
        1,
        rng.uniform(0, 1, len(SETTING.shared_features)),
        rng.normal(size=(SETTING.n_actors, len(SETTING.actor_features))),
        np.ones(SETTING.n_actors, dtype=bool),
    )


@pytest.mark.parametrize("name", LEARNING)
def test_primed_policy_equals_online_learner(name: str, tmp_path: Path) -> None:
    path = tmp_path / "ledger.csv"
    write_ledger(path, logged_stream(60, seed=3))
    primed = primed_policy(name, str(path))
    primed.bind(SETTING, np.random.default_rng(9))
    online = registry.make(name, {})
    online.bind(SETTING, np.random.default_rng(9))
    for request, actor, reward in logged_stream(60, seed=3):
        # online sees every actor's context row; the ledger only the chosen one
        online.update(request, Decision(actor, 0.25), reward)
    fresh = registry.make(name, {})
    fresh.bind(SETTING, np.random.default_rng(9))
    for seed in range(3):
        request = probe(seed)
        p, o, f = primed.select(request), online.select(request), fresh.select(request)
        assert p == o
        # same operations on the same numbers: equal to rounding (rtol 1e-12)
        np.testing.assert_allclose(primed.last_scores, online.last_scores, rtol=1e-12)
        assert not np.allclose(primed.last_scores, fresh.last_scores)  # priming mattered
        for policy, decision in ((primed, p), (online, o), (fresh, f)):
            policy.update(request, decision, 1.0)


def test_rebind_reprimes_from_scratch(tmp_path: Path) -> None:
    path = tmp_path / "ledger.csv"
    write_ledger(path, logged_stream(30, seed=4))
    policy = primed_policy("linucb_hybrid", path)
    policy.bind(SETTING, np.random.default_rng(0))
    policy.select(probe(0))
    before = policy.last_scores.copy()
    policy.update(probe(0), Decision(2), 5.0)
    policy.bind(SETTING, np.random.default_rng(0))
    policy.select(probe(0))
    np.testing.assert_array_equal(policy.last_scores, before)


def test_list_of_paths_and_gzip(tmp_path: Path) -> None:
    stream = list(logged_stream(40, seed=5))
    write_ledger(tmp_path / "a.csv", stream[:25])
    write_ledger(tmp_path / "b.csv.gz", stream[25:], compress=True)
    write_ledger(tmp_path / "all.csv", stream)
    split = primed_policy("linucb_disjoint", [tmp_path / "a.csv", tmp_path / "b.csv.gz"])
    whole = primed_policy("linucb_disjoint", tmp_path / "all.csv")
    split.bind(SETTING, np.random.default_rng(0))
    whole.bind(SETTING, np.random.default_rng(0))
    assert split.select(probe(1)) == whole.select(probe(1))
    np.testing.assert_array_equal(split.last_scores, whole.last_scores)


def test_replayed_requests_hold_only_the_chosen_row(tmp_path: Path) -> None:
    path = tmp_path / "ledger.csv"
    stream = list(logged_stream(5, seed=6))
    write_ledger(path, stream)
    replayed = list(ledger_requests(read_prior(path, SETTING), SETTING))
    assert len(replayed) == 5
    for (request, decision, reward), (orig, actor, r) in zip(replayed, stream, strict=True):
        assert decision == Decision(actor, 0.25) and reward == r
        assert request.subtask == orig.subtask and request.event == orig.event
        np.testing.assert_array_equal(request.z, orig.z)
        np.testing.assert_array_equal(request.contexts[actor], orig.contexts[actor])
        others = np.delete(request.contexts, actor, axis=0)
        assert not others.any() and request.available.sum() == 1


def test_unknown_names_and_missing_columns_raise(tmp_path: Path) -> None:
    path = tmp_path / "ledger.csv"
    write_ledger(path, logged_stream(3, seed=7))
    lines = path.read_text().splitlines()
    header = lines[0].split(",")
    actor_col = header.index("actor")
    row = lines[2].split(",")
    row[actor_col] = "zorg"
    (tmp_path / "bad_actor.csv").write_text("\n".join([lines[0], lines[1], ",".join(row)]) + "\n")
    with pytest.raises(ValueError, match=r"bad_actor\.csv.*line 3.*'zorg'"):
        primed_policy("klempucb", tmp_path / "bad_actor.csv").bind(
            SETTING, np.random.default_rng(0)
        )
    row = lines[1].split(",")
    row[header.index("subtask")] = "dance"
    (tmp_path / "bad_subtask.csv").write_text("\n".join([lines[0], ",".join(row)]) + "\n")
    with pytest.raises(ValueError, match=r"bad_subtask\.csv.*line 2.*subtask 'dance'"):
        list(ledger_requests(read_prior(tmp_path / "bad_subtask.csv", SETTING), SETTING))
    keep = [i for i, c in enumerate(header) if c != "x_stress"]
    text = "\n".join(",".join(line.split(",")[i] for i in keep) for line in lines) + "\n"
    (tmp_path / "no_stress.csv").write_text(text)
    with pytest.raises(ValueError, match=r"no_stress\.csv.*x_stress"):
        list(ledger_requests(read_prior(tmp_path / "no_stress.csv", SETTING), SETTING))


def test_a_prior_whose_rows_were_not_handed_in_is_refused(tmp_path: Path) -> None:
    # policies never open files: binding without the rows must not silently skip priming
    path = tmp_path / "ledger.csv"
    write_ledger(path, logged_stream(3, seed=8))
    with pytest.raises(ValueError, match=r"not handed in"):
        registry.make("linucb_hybrid", {"prior": str(path)}).bind(SETTING, np.random.default_rng(0))


def test_a_non_number_is_named_by_file_line_and_column(tmp_path: Path) -> None:
    path = tmp_path / "ledger.csv"
    write_ledger(path, logged_stream(3, seed=8))
    lines = path.read_text().splitlines()
    column = lines[0].split(",").index("x_stress")
    row = lines[3].split(",")
    row[column] = "high"
    (tmp_path / "bad_number.csv").write_text("\n".join([*lines[:3], ",".join(row)]) + "\n")
    with pytest.raises(
        ValueError, match=r"bad_number\.csv: row at line 4: column 'x_stress'.*'high'"
    ):
        read_prior(tmp_path / "bad_number.csv", SETTING)


def test_engines_hand_the_prior_to_the_policy(tmp_path: Path) -> None:
    # a study with `prior:` reads the ledger on the simulator's side; the lockstep
    # engine primes the policy before its first decision
    from conftest import small_scenario

    from ledger.csvtext import LedgerFormatter, header_line
    from mission.engine.lockstep import run_block
    from mission.engine.model import RequestModel

    logging = small_scenario(policies=[{"name": "random"}], runs=1)
    result = run_block(logging, [0], RequestModel(logging))[0]
    path = tmp_path / "ledger.csv"
    path.write_text(header_line(result.columns) + LedgerFormatter().rows(result.columns))
    plain = small_scenario(policies=[{"name": "linucb_hybrid"}], runs=1)
    primed = small_scenario(policies=[{"name": "linucb_hybrid", "prior": str(path)}], runs=1)
    fresh = LedgerFormatter().rows(run_block(plain, [0], RequestModel(plain))[0].columns)
    block = LedgerFormatter().rows(run_block(primed, [0], RequestModel(primed))[0].columns)
    assert block != fresh  # priming changed the decisions
