"""Every policy's logged probability is the chance of the logged choice under its own
randomisation: checked by Monte Carlo (the policy's own repeated choices) and, where the
chance has a closed form, against that form."""

from __future__ import annotations

import numpy as np
import pytest

from policies import registry
from policies.base import Decision, Request, Setting

NAMES = [n for n in registry.names() if not n.startswith("test_")]
#: deterministic policies whose ``select`` moves their own state on (m_ucb's forced
#: exploration schedule counts selections; conservative_linucb keeps every play whose
#: reward is still outstanding): repeating a select is not repeating one draw
SELECT_ADVANCES = {"conservative_linucb", "m_ucb"}
N_ACTORS, REPEATS = 5, 3000


def setting_for(n: int) -> Setting:
    rng = np.random.default_rng(99)
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * (n - 2) + ("ground",) * 2,
        subtask_names=("s0", "s1"),
        shared_features=("z0",),
        actor_features=("x0", "x1"),
        knowledge={
            "success_failure_ratio": rng.uniform(0.5, 3.0, size=(n, 2)),
            "informed_table": rng.integers(0, 10, size=(2, n)).astype(float),
        },
    )


def learnt(name: str, seed: int):
    """A bound policy after 40 updates on a fixed random stream (state then held fixed)."""
    policy = registry.make(name, {})
    setting = setting_for(N_ACTORS)
    policy.bind(setting, np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    for t in range(40):
        request = Request(
            int(rng.integers(2)),
            rng.normal(size=1),
            rng.normal(size=(N_ACTORS, 2)),
            np.ones(N_ACTORS, dtype=bool),
            event=t,
        )
        decision = policy.select(request)
        policy.update(request, decision, float(rng.normal(0.5 + 0.1 * decision.actor, 0.3)))
    return policy


@pytest.mark.parametrize("mask", ["all", "some"])
@pytest.mark.parametrize("name", NAMES)
@pytest.mark.slow
def test_logged_probability_is_the_choice_frequency(name: str, mask: str) -> None:
    if name in SELECT_ADVANCES:
        pytest.skip("select moves the policy's state on: test_deterministic_ones_log_one")
    policy = learnt(name, seed=3)
    rng = np.random.default_rng(5)
    available = np.ones(N_ACTORS, dtype=bool)
    if mask == "some":
        available[[1, 3]] = False
    request = Request(0, rng.normal(size=1), rng.normal(size=(N_ACTORS, 2)), available, event=40)
    # no update between the repeats: the policy's state is fixed, only its draws vary
    decisions = [policy.select(request) for _ in range(REPEATS)]
    chosen = np.array([d.actor for d in decisions])
    assert available[chosen].all()
    logged: dict[int, float] = {}
    for d in decisions:
        # a fixed state gives one probability per actor
        assert logged.setdefault(d.actor, d.probability) == pytest.approx(d.probability, abs=1e-12)
    for actor, p in logged.items():
        freq = np.mean(chosen == actor)
        se = np.sqrt(p * (1 - p) / REPEATS)
        assert abs(freq - p) <= 4.5 * se + 1e-12, (actor, freq, p)
    # the actors never chosen had (almost) no chance: what the chosen ones logged adds up
    assert sum(logged.values()) == pytest.approx(1.0, abs=4.5 / np.sqrt(REPEATS))


def test_random_logs_one_over_the_available_count() -> None:
    policy = registry.make("random", {})
    policy.bind(setting_for(N_ACTORS), np.random.default_rng(0))
    for available in ([1, 1, 1, 1, 1], [1, 0, 1, 0, 1], [0, 0, 0, 1, 0]):
        mask = np.array(available, dtype=bool)
        request = Request(0, np.zeros(1), np.zeros((N_ACTORS, 2)), mask)
        for _ in range(50):
            decision = policy.select(request)
            assert mask[decision.actor]
            assert decision.probability == 1.0 / mask.sum()


@pytest.mark.parametrize("epsilon", [0.0, 0.25, 1.0])
def test_epsilon_greedy_logs_the_closed_form_even_with_tied_scores(epsilon: float) -> None:
    """Untrained, every score ties at 0: greedy is the lowest available index, and the
    logged chance is 1 - eps + eps / k for it and eps / k for the others."""
    policy = registry.make("epsilon_greedy", {"epsilon": epsilon})
    policy.bind(setting_for(N_ACTORS), np.random.default_rng(1))
    mask = np.array([0, 1, 1, 0, 1], dtype=bool)
    request = Request(0, np.zeros(1), np.ones((N_ACTORS, 2)), mask)
    k = mask.sum()
    expected = {1: 1 - epsilon + epsilon / k, 2: epsilon / k, 4: epsilon / k}
    decisions = [policy.select(request) for _ in range(REPEATS)]
    for d in decisions:
        assert d.probability == pytest.approx(expected[d.actor], abs=1e-15)
    chosen = np.array([d.actor for d in decisions])
    for actor, p in expected.items():
        assert abs(np.mean(chosen == actor) - p) <= 4.5 * np.sqrt(p * (1 - p) / REPEATS) + 1e-12


@pytest.mark.parametrize(
    "name",
    # built-ins only: an installed plugin (examples/policy_plugin's) may sample
    [
        n
        for n in NAMES
        if n not in {"random", "epsilon_greedy", "lints", "softmax", "softmax_table"}
        and registry.get(n).__module__.startswith("policies.")
    ],
)
def test_deterministic_policies_log_one_and_ignore_their_stream(name: str) -> None:
    """A policy that logs 1.0 must choose the same with any random stream (ties included)."""
    a, b = learnt(name, seed=3), learnt(name, seed=3)
    a.bind(a.setting, np.random.default_rng(11))
    b.bind(b.setting, np.random.default_rng(12))
    rng = np.random.default_rng(2)
    for t in range(60):
        mask = rng.random(N_ACTORS) < 0.7
        mask[rng.integers(N_ACTORS)] = True
        contexts = np.round(rng.normal(size=(N_ACTORS, 2)), 1) * (t % 4 != 0)  # ties
        request = Request(t % 2, rng.normal(size=1), contexts, mask, event=t)
        da, db = a.select(request), b.select(request)
        assert da == db and da.probability == 1.0
        a.update(request, da, 0.4)
        b.update(request, Decision(db.actor, db.probability), 0.4)


@pytest.mark.parametrize("name", sorted(SELECT_ADVANCES))
def test_deterministic_ones_log_one_and_choose_alike_from_one_state(name: str) -> None:
    import copy

    policy = learnt(name, seed=3)
    rng = np.random.default_rng(5)
    request = Request(
        0,
        rng.normal(size=1),
        rng.normal(size=(N_ACTORS, 2)),
        np.ones(N_ACTORS, dtype=bool),
        event=40,
    )
    a, b = copy.deepcopy(policy).select(request), copy.deepcopy(policy).select(request)
    assert a == b and a.probability == 1.0
