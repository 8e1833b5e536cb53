"""Reward, cost, penalties, proficiency and the oracle (model-spec section 5)."""

from __future__ import annotations

import numpy as np
from conftest import small_scenario
from hypothesis import given, settings
from hypothesis import strategies as st

from mission.actors import EVA, HABITAT, OFF_DUTY, ON_DUTY, SLEEPING
from mission.engine.kernel import OnlineDecisions
from mission.engine.model import RequestModel
from mission.rewards import Population, draw_population
from policies.base import BaseSelector, Decision


def _population(weights: np.ndarray, costs: np.ndarray) -> Population:
    n_actors, n_types = weights.shape[:2]
    ones = np.ones((n_actors, n_types))
    return Population(ones, ones, weights, costs)


class Always(BaseSelector):
    """Chooses one fixed actor."""

    def __init__(self, actor: int = 0):
        self.actor = actor

    def select(self, request):
        return Decision(self.actor)


def _model_and_arrays(codes, state, tick=0.0, subtask=0, weights=None, costs=None):
    scenario = small_scenario(subtasks=2)
    A = len(scenario.actors)
    if weights is None:
        weights = np.tile(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]), (A, 2, 1))
    costs = np.array([4.0, 7.0]) if costs is None else costs
    model = RequestModel(scenario, _population(weights, costs))
    arrays = model.event_arrays(
        np.array([tick]), np.array([codes]), np.array([state]), np.array([subtask])
    )
    return model, arrays


def test_benefit_cost_and_reward_by_hand():
    # tick 0: season sin(0) = 0, light max((sin 0 - 0)/2, 0) = 0, so z = [0, 0] and
    # base = x . w[2:] = 3*0.3 + 2*0.4 + 1*0.5 + 0.5*0.6 = 0.9 + 0.8 + 0.5 + 0.3 = 2.5
    x = [3.0, 2.0, 1.0, 0.5]
    codes = [HABITAT, SLEEPING, EVA, OFF_DUTY]
    model, arrays = _model_and_arrays(codes, [x] * 4)
    np.testing.assert_allclose(arrays.z, [[0.0, 0.0]])
    np.testing.assert_allclose(arrays.base, [[2.5, 2.5, 2.5, 2.5]])
    # cost c_0 = 4; +100 asleep (sleeping or off duty); +10 on EVA
    np.testing.assert_allclose(arrays.cost, [[4.0, 104.0, 14.0, 104.0]])
    np.testing.assert_array_equal(arrays.asleep, [[False, True, False, True]])
    assignment = OnlineDecisions(model, Always(2))
    assignment.selector.bind(model.setting({}), np.random.default_rng(0))
    assignment.assign(0, 0, arrays, 0, 0.0)
    r = assignment.records
    assert r["benefit"] == [2.5]  # proficiency 1.0
    assert r["cost"] == [14.0]
    assert r["reward"] == [2.5 / 14.0]
    assert r["oracle_actor"] == [0]  # habitat: cheapest
    assert r["oracle_reward"] == [2.5 / 4.0]


def test_shared_context_enters_benefit():
    # a quarter sol in: sin(2*pi*t/ticks_per_sol) = 1; season ~ 0 (7 sols << a year)
    scenario = small_scenario()
    ticks_per_sol = scenario.clock.ticks_per_hour * scenario.clock.hours_per_day
    model, arrays = _model_and_arrays([ON_DUTY] * 4, [[0.0] * 4] * 4, tick=ticks_per_sol / 4)
    e_s, e_l = arrays.z[0]
    assert abs(e_s - np.sin(2 * np.pi * (ticks_per_sol / 4) / (ticks_per_sol * 668.6))) < 1e-15
    assert abs(e_l - (1.0 - e_s) / 2.0) < 1e-12
    np.testing.assert_allclose(arrays.base[0], 0.1 * e_s + 0.2 * e_l, rtol=1e-12)


def test_proficiency_grows_per_assignment_and_respects_cap():
    model, arrays = _model_and_arrays([HABITAT] * 4, [[1.0, 1.0, 1.0, 1.0]] * 4)
    sel = Always(1)
    sel.bind(model.setting({}), np.random.default_rng(0))
    a = OnlineDecisions(model, sel)
    for e in range(3):
        a.assign(e, 0, arrays, 0, 0.0)
    # +0.1 per assignment of that type; other types and actors untouched
    np.testing.assert_allclose(a.proficiency[:, 0], [1.0, 1.3, 1.0, 1.0])
    np.testing.assert_allclose(a.proficiency[:, 1], [1.0] * 4)
    # benefit of the 3rd assignment used proficiency 1.2 (before its own increment)
    base = arrays.base[0, 1]
    assert a.records["benefit"][2] == base * (1.0 + 0.1 + 0.1)

    capped = RequestModel(
        small_scenario(subtasks=2, humans={"proficiency_cap": 1.15}), model.population
    )
    b = OnlineDecisions(capped, sel)
    for e in range(3):
        b.assign(e, 0, arrays, 0, 0.0)
    np.testing.assert_allclose(b.proficiency[1, 0], 1.15)


def test_population_is_fixed_by_its_own_seed_and_in_range():
    s1 = small_scenario(seed=1)
    s2 = small_scenario(seed=2)
    p1, p2 = draw_population(s1), draw_population(s2)
    np.testing.assert_array_equal(p1.weights, p2.weights)  # Monte Carlo seed does not matter
    p3 = draw_population(small_scenario(rewards={"population_seed": 99}))
    assert not np.array_equal(p1.weights, p3.weights)
    crew = np.array([a.kind == "crew" for a in s1.actors])
    assert p1.successes[crew].min() >= 1 and p1.successes[crew].max() <= 10
    assert p1.successes[~crew].min() >= 5 and p1.successes[~crew].max() <= 10
    assert ((p1.weights > 0) & (p1.weights < 1)).all()
    assert ((p1.costs >= 1) & (p1.costs <= 10)).all()


@settings(max_examples=60, deadline=None)
@given(
    seed=st.integers(0, 2**31),
    n_actors=st.integers(1, 6),
    chosen=st.integers(0, 5),
)
def test_oracle_is_the_best_actor_and_regret_is_non_negative(seed, n_actors, chosen):
    rng = np.random.default_rng(seed)
    scenario = small_scenario(actors={"crew": n_actors, "ground": 0}, subtasks=2)
    weights = rng.random((n_actors, 2, 6))
    model = RequestModel(scenario, _population(weights, rng.uniform(1, 10, 2)))
    codes = rng.integers(0, 3, size=(1, n_actors))
    state = rng.uniform(0, 30, size=(1, n_actors, 4))
    arrays = model.event_arrays(np.array([rng.uniform(0, 5000)]), codes, state, np.array([1]))
    sel = Always(chosen % n_actors)
    sel.bind(model.setting({}), rng)
    a = OnlineDecisions(model, sel)
    a.proficiency[:] = rng.uniform(1, 5, size=a.proficiency.shape)
    prof = a.proficiency[:, 1].copy()
    a.assign(0, 1, arrays, 0, 0.0)
    every = arrays.base[0] * prof / arrays.cost[0]
    assert a.records["oracle_reward"][0] == every.max()
    assert every[a.records["oracle_actor"][0]] == every.max()
    assert a.records["oracle_reward"][0] - a.records["reward"][0] >= 0.0
