"""conservative_linucb (Kazerouni et al. 2017, CLUCB2): it plays the baseline until a
pessimistic bound says its own choice keeps the cumulative reward above (1 - alpha)
times the baseline's, and its bookkeeping survives rewards told late and out of order."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import small_scenario

from mission.config import ScenarioError
from mission.engine.choose import run_engine
from mission.run_frames import frame
from policies import registry
from policies.base import Request, Setting

N, D = 3, 2
SETTING = Setting(
    actor_names=("a", "b", "c"),
    actor_kinds=("crew", "crew", "ground"),
    subtask_names=("drill",),
    shared_features=(),
    actor_features=("f1", "f2"),
    knowledge={"informed_table": np.array([[5.0, 1.0, 0.0]])},  # the table says "a"
)
# a linear world: reward = x . theta of the actor; "c" is best, "b" worst, the table's "a" between
THETA = np.array([[0.5, 0.4], [0.05, 0.02], [1.0, 0.8]])


def requests(steps: int, seed: int):
    rng = np.random.default_rng(seed)
    for t in range(steps):
        contexts = rng.uniform(0.5, 1.5, size=(N, D))
        yield Request(0, np.zeros(0), contexts, np.ones(N, dtype=bool), event=t)


def play(policy, steps: int = 400, seed: int = 0, delay: int = 0):
    """Run ``policy`` in the linear world; each reward is told ``delay`` requests late.

    Returns the rewards earned and those the table would have earned, per request.
    """
    earned, table, outstanding = [], [], []
    for request in requests(steps, seed):
        decision = policy.select(request)
        assert decision.probability == 1.0
        means = (request.contexts * THETA).sum(axis=1)
        earned.append(means[decision.actor])
        table.append(means[0])
        outstanding.append((request, decision, float(means[decision.actor])))
        while len(outstanding) > delay:
            # the oldest reward first, except every third one overtaken by a newer one
            i = min(1, len(outstanding) - 1) if request.event % 3 == 0 else 0
            policy.update(*outstanding.pop(i))
    for item in outstanding:
        policy.update(*item)
    return np.array(earned), np.array(table)


def bound(**params):
    policy = registry.make("conservative_linucb", params)
    policy.bind(SETTING, np.random.default_rng(0))
    return policy


def test_it_starts_on_the_table_and_learns_to_leave_it_safely() -> None:
    policy = bound(alpha=0.1)
    earned, table = play(policy)
    ratio = np.cumsum(earned) / np.cumsum(table)
    assert ratio.min() >= 0.9  # the constraint at every request, from the first
    assert earned[0] == table[0]  # no slack yet: the table's choice
    assert policy.learner_share > 0.5  # the better actor found and played
    assert ratio[-1] > 1.5


def test_a_loose_alpha_spends_its_budget_but_no_more() -> None:
    earned, table = play(bound(alpha=0.5))
    ratio = np.cumsum(earned) / np.cumsum(table)
    assert 0.5 <= ratio.min() < 0.95  # it tried the worst actor, within its budget


@pytest.mark.parametrize("delay", [1, 5])
def test_late_rewards_keep_the_constraint_and_clear_the_pending_plays(delay: int) -> None:
    policy = bound(alpha=0.1)
    earned, table = play(policy, delay=delay)
    assert (np.cumsum(earned) / np.cumsum(table)).min() >= 0.9
    assert policy.lane.pending == {}
    # every baseline play's reward has arrived: nothing of it is left in the functional
    # but the learner's plays (no alpha * phi_b terms of pending plays)
    assert policy.learner_share > 0.3


def test_a_smaller_alpha_explores_less() -> None:
    shares = [bound(alpha=a) for a in (0.01, 0.1, 0.5)]
    for policy in shares:
        play(policy, steps=150)
    got = [p.learner_share for p in shares]
    assert got == sorted(got) and got[0] < got[-1]


def test_alpha_zero_never_leaves_a_table_it_cannot_prove_worse() -> None:
    policy = bound(alpha=0.0)
    earned, table = play(policy, steps=100)
    assert (earned >= table).all()


def test_the_known_sum_is_alpha_times_the_baseline_rewards_observed() -> None:
    policy = bound(alpha=0.2)
    earned, table = play(policy, steps=200)
    baseline_plays = earned == table  # where the table's actor was chosen
    lane = policy.lane
    assert lane.known[0] == pytest.approx(0.2 * earned[baseline_plays].sum(), rel=1e-9)


@pytest.mark.parametrize(
    ("baseline", "why"),
    [("nope", "not a registered policy"), ("linucb_hybrid", "must be a fixed policy")],
)
def test_a_baseline_that_is_not_a_fixed_deterministic_policy_is_refused(
    baseline: str, why: str
) -> None:
    with pytest.raises(ScenarioError, match=why):
        small_scenario(policies=[{"name": "conservative_linucb", "baseline": baseline}])


def test_it_gets_the_baselines_knowledge_and_follows_it_at_first() -> None:
    scenario = small_scenario(
        policies=[
            {"name": "informed_static"},
            {"name": "conservative_linucb"},
            {"name": "conservative_linucb", "label": "c_sf", "baseline": "uninformed_static"},
            {"name": "uninformed_static"},
        ]
    )
    ledger = frame(run_engine(scenario, 0).columns)
    first = ledger[ledger["event"] < 3]
    actor = first.groupby("policy", observed=True)["actor"].agg(lambda a: a.astype(str).tolist())
    assert actor["informed_static"] != actor["uninformed_static"]  # the check can fail
    assert actor["conservative_linucb"] == actor["informed_static"]
    assert actor["c_sf"] == actor["uninformed_static"]
    assert registry.make("conservative_linucb", {"baseline": "uninformed_static"}).requires == {
        "success_failure_ratio"
    }


def test_in_task_mode_with_late_rewards_every_baseline_play_is_credited() -> None:
    """Four robots, help that takes time and rewards told on completion: requests are
    decided with rewards outstanding; at the end of the run none is left pending, and
    the known sum is alpha times the observed rewards of the baseline's plays."""
    from mission.engine.model import RequestModel, knowledge, make_selector
    from mission.engine.tasks import OnlineDecisions, simulate_policy
    from mission.world import run_seed

    scenario = small_scenario(
        failures={"mode": "tasks", "robots": ["R1", "R2", "R3", "R4"]},
        subtasks=[
            {"name": s, "duration_minutes": 10.0, "failure_probability": 0.7}
            for s in ("navigate", "manipulate", "handle_sample")
        ],
        tasks={"default": {"queue": ["navigate", "manipulate", "handle_sample"]}},
        assistance={"duration": {"crew": {"distribution": "fixed", "mean_minutes": 30}}},
        policies=[{"name": "conservative_linucb", "baseline": "uninformed_static"}],
        clock={"duration_days": 0.5},
    )
    assert scenario.assistance.feedback == "on_completion"
    model = RequestModel(scenario)
    seed = run_seed(scenario.seed, 0)
    selector = make_selector(scenario, model, 0, seed, knowledge(model, None))
    outstanding, credited = [], []
    update = selector.update

    def counting(request, decision, reward):
        outstanding.append(len(selector.lane.pending))
        waiting = selector.lane.pending[request.event][0]  # this decision's, by its event
        credited.append(reward if waiting[0] else 0.0)
        update(request, decision, reward)

    selector.update = counting
    decisions = OnlineDecisions(model, selector)
    simulate_policy(scenario, model, seed, decisions)
    records = decisions.records
    assert len(records["actor"]) > 20 and max(outstanding) >= 2  # rewards came late
    told = len(outstanding)
    assert told <= len(records["actor"])
    # plays whose help had not ended by the end of the run are still pending, no others
    assert len(selector.lane.pending) == len(records["actor"]) - told
    assert selector.lane.known[0] == pytest.approx(0.1 * sum(credited), rel=1e-12)
    assert sum(credited) > 0


def test_a_warm_start_trains_the_model_and_grants_no_slack() -> None:
    """Logged rows are not this run's requests: they teach the model, but the baseline's
    observed rewards of this run (the constraint's known sum) start from zero. What the
    model learnt can prove a choice safe without any slack: "c", seen paying 1.8 on
    rows of ones, beats 0.9 times the most the table's "a" may pay (its prior width)."""
    from policies.warmstart import LoggedRows

    n = 30
    rows = LoggedRows(
        subtask=["drill"] * n,
        actor=["c"] * n,
        observed_reward=[1.8] * n,
        shared=np.zeros((n, 0)),
        chosen_context=np.ones((n, D)),
        probability=[1.0] * n,
        event=list(range(n)),
        hours=[0.0] * n,
    )
    policy = registry.make("conservative_linucb", {"prior": "logged.csv"})
    policy.hand_prior([rows])
    policy.bind(SETTING, np.random.default_rng(0))
    lane = policy.lane
    assert lane.model.theta[0, 0, 2] @ np.ones(D) == pytest.approx(1.8 * n / (n + 0.5), rel=1e-6)
    assert lane.known[0] == 0.0 and not lane.v.any() and lane.pending == {}
    request = next(requests(1, 0))
    assert policy.select(request).actor == 2
    assert lane.last_safety[0] > 0.0
    cold = bound()
    assert cold.select(request).actor == 0 and cold.lane.last_safety[0] < 0.0
