"""Learning policies: regret on planted models, drift, choice probabilities, invariants."""

from __future__ import annotations

import inspect

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from policies import registry
from policies.base import Decision, Request, Setting
from policies.thompson import argmax_probability, choice_probabilities

CONTEXTUAL = ["linucb_hybrid", "linucb_disjoint", "lints", "linucb_discounted", "epsilon_greedy"]


def make_setting(n: int, k: int, d: int, n_subtasks: int = 1, knowledge=None) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=tuple(f"s{j}" for j in range(n_subtasks)),
        shared_features=tuple(f"z{i}" for i in range(k)),
        actor_features=tuple(f"x{i}" for i in range(d)),
        knowledge=knowledge or {},
    )


def planted_regret(
    name: str, params: dict, seed: int, steps: int = 3000, greedy: bool = False
) -> np.ndarray:
    """Per-decision regret on ``r = z.beta + x_a.theta_a + N(0, 0.1^2)``, 5 arms, k=2, d=4.

    With ``greedy``, the regret of the actor with the best ``last_scores`` (the
    policy's exploitation choice) instead of the regret of the actor chosen.
    """
    n, k, d = 5, 2, 4
    rng = np.random.default_rng(seed)
    beta, theta = rng.normal(size=k), rng.normal(size=(n, d))
    policy = registry.make(name, params)
    policy.bind(make_setting(n, k, d), np.random.default_rng(seed + 1))
    available = np.ones(n, dtype=bool)
    regret = np.empty(steps)
    for t in range(steps):
        z, X = rng.normal(size=k), rng.normal(size=(n, d))
        mean = z @ beta + np.einsum("nd,nd->n", X, theta)
        request = Request(0, z, X, available, event=t)
        decision = policy.select(request)
        policy.update(request, decision, mean[decision.actor] + rng.normal(scale=0.1))
        actor = int(np.argmax(policy.last_scores)) if greedy else decision.actor
        regret[t] = mean.max() - mean[actor]
    return regret


# linucb_discounted: gamma = 0.99 forgets after ~100 decisions by design (about 20
# per arm in d = 4, with the unmodelled z.beta as extra noise), which leaves a
# regret floor on a stationary stream; 0.998 suits a stationary stream.
PLANTED_PARAMS = {"linucb_discounted": {"gamma": 0.998}}


@pytest.mark.parametrize("name", [p for p in CONTEXTUAL if p != "epsilon_greedy"])
@pytest.mark.slow
def test_regret_falls_on_planted_linear_model(name: str) -> None:
    regret = planted_regret(name, PLANTED_PARAMS.get(name, {}), seed=0)
    first, last = regret[:500].mean(), regret[-500:].mean()
    assert first > 0.02  # the first decisions do cost something
    assert last < first / 5


@pytest.mark.slow
def test_epsilon_greedy_regret_falls_on_planted_linear_model() -> None:
    # A constant epsilon keeps a regret floor of about epsilon * (regret of a
    # uniform choice) ~ 0.15 at the default 0.1, close to what the first 500
    # decisions cost in all; so the fifth-of-the-start criterion applies to the
    # greedy (exploitation) choice, and the realised regret must still fall.
    greedy = planted_regret("epsilon_greedy", {}, seed=0, greedy=True)
    assert greedy[:500].mean() > 0.02
    assert greedy[-500:].mean() < greedy[:500].mean() / 5
    realised = planted_regret("epsilon_greedy", {}, seed=0)
    assert realised[-500:].mean() < realised[:500].mean()
    # with little exploration the realised regret itself falls fivefold
    small = planted_regret("epsilon_greedy", {"epsilon": 0.002}, seed=0)
    assert small[-500:].mean() < small[:500].mean() / 5


def test_discounted_with_gamma_one_is_disjoint() -> None:
    a = planted_regret("linucb_discounted", {"gamma": 1.0}, seed=3, steps=600)
    b = planted_regret("linucb_disjoint", {}, seed=3, steps=600)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def drifting_choices(name: str, params: dict, steps: int = 2600, change: int = 1300) -> np.ndarray:
    """Three actors; actor 0 is best until ``change``, then actor 1 is."""
    n = 3
    rng = np.random.default_rng(11)
    policy = registry.make(name, {"intercept": True, **params})
    policy.bind(make_setting(n, 0, 1), np.random.default_rng(12))
    available = np.ones(n, dtype=bool)
    before, after = np.array([1.0, 0.6, 0.3]), np.array([0.2, 0.6, 0.3])
    chosen = np.empty(steps, dtype=int)
    for t in range(steps):
        X = rng.uniform(0.0, 1.0, size=(n, 1))  # an uninformative actor feature
        means = before if t < change else after
        request = Request(0, np.zeros(0), X, available, event=t)
        decision = policy.select(request)
        policy.update(request, decision, means[decision.actor] + rng.normal(scale=0.1))
        chosen[t] = decision.actor
    return chosen


@pytest.mark.slow
def test_discounted_recovers_after_change_disjoint_does_not() -> None:
    discounted = drifting_choices("linucb_discounted", {"gamma": 0.99})
    disjoint = drifting_choices("linucb_disjoint", {})
    # both had found the first best actor before the change
    assert np.mean(discounted[1000:1300] == 0) > 0.8
    assert np.mean(disjoint[1000:1300] == 0) > 0.8
    # window 100..1000 decisions after the change: the old mean of actor 0 (about
    # 1200 pulls at 1.0) keeps the undiscounted model on it for ~1000 more pulls
    window = slice(1400, 2300)
    assert np.mean(discounted[window] == 1) > 0.7
    assert np.mean(disjoint[window] == 1) < 0.2


def test_thompson_probability_matches_monte_carlo() -> None:
    rng = np.random.default_rng(5)
    mean = np.array([0.3, 0.5, 0.45, 0.1, 0.5])
    sd = np.array([0.2, 0.05, 0.3, 0.0, 0.1])
    available = np.array([True, True, True, True, False])
    draws = mean + sd * rng.standard_normal((400_000, 5))
    draws[:, ~available] = -np.inf
    freq = np.bincount(np.argmax(draws, axis=1), minlength=5) / len(draws)
    probs = [argmax_probability(mean, sd, a, available) for a in range(4)]
    # Monte Carlo standard error <= 0.0008; quadrature error far below
    np.testing.assert_allclose(probs, freq[:4], atol=4e-3)
    assert sum(probs) == pytest.approx(1.0, abs=1e-9)
    # a deterministic score ties go to the lower index
    tie = argmax_probability(np.array([1.0, 1.0]), np.zeros(2), 0, np.ones(2, dtype=bool))
    assert tie == 1.0


def reference_probability(mean, sd, actor, available, dps: int = 20) -> float:
    """P(actor's score is the largest), by mpmath quadrature at ``dps`` digits.

    Independent of the policy's rule: mpmath's own degree-doubling Gauss-Legendre,
    cut at more points (+-11 sd and more offsets) and in 20-digit arithmetic.
    """
    mp = pytest.importorskip("mpmath")
    with mp.workdps(dps):
        c = actor
        mu = [mp.mpf(float(m)) for m in mean]
        s = [mp.mpf(float(x)) for x in sd]
        rivals = [j for j in range(len(mean)) if available[j] and j != c]
        fixed = [j for j in rivals if sd[j] == 0]
        random = [j for j in rivals if sd[j] > 0]
        if sd[c] == 0:
            if any(mean[j] > mean[c] or (mean[j] == mean[c] and j < c) for j in fixed):
                return 0.0
            return float(mp.fprod(mp.ncdf((mu[c] - mu[j]) / s[j]) for j in random))
        lo, hi = mu[c] - 11 * s[c], mu[c] + 11 * s[c]
        if fixed:
            lo = max(lo, max(mu[j] for j in fixed))
        if lo >= hi:
            return 0.0
        cuts = {lo, hi}
        for j in [*random, c]:
            for k in (-11, -8, -6, -4, -3, -2, -1, 0, 1, 2, 3, 4, 6, 8, 11):
                if lo < mu[j] + k * s[j] < hi:
                    cuts.add(mu[j] + k * s[j])

        def f(x):
            v = mp.npdf(x, mu[c], s[c])
            for j in random:
                t = (x - mu[j]) / s[j]
                if t < -40:
                    return mp.mpf(0)
                if t < 11:  # above, Phi = 1 to 28 digits
                    v *= mp.ncdf(t)
            return v

        return float(mp.quad(f, sorted(cuts), method="gauss-legendre"))


def test_thompson_probability_of_a_wide_score_against_a_narrow_one() -> None:
    """The issue's case: the 64-point Gauss-Hermite rule logged 0.347 for 0.382."""
    mean, sd, both = np.array([0.0, 0.3]), np.array([1.0, 0.01]), np.ones(2, dtype=bool)
    # exact: P(X0 > X1) = P(N(-0.3, 1 + 1e-4) > 0) = Phi(-0.3 / sqrt(1.0001))
    from scipy.special import ndtr

    exact = float(ndtr(-0.3 / np.sqrt(1.0001)))
    assert exact == pytest.approx(0.382094298, abs=1e-9)
    assert argmax_probability(mean, sd, 0, both) == pytest.approx(exact, abs=1e-12)
    assert argmax_probability(mean, sd, 1, both) == pytest.approx(1 - exact, abs=1e-12)


@pytest.mark.slow
@pytest.mark.parametrize("n", [2, 3, 5, 10, 20])
def test_thompson_probability_matches_high_precision_reference(n: int) -> None:
    """Within 1e-9 of a 20-digit reference, sd ratios 1 to 1000, with ties and gaps."""
    rng = np.random.default_rng(n)
    for ratio in (1.0, 10.0, 100.0, 1000.0):
        sd = 0.05 * np.exp(rng.uniform(0.0, np.log(ratio), size=n))
        sd[0], sd[-1] = 0.05, 0.05 * ratio  # the ratio is attained
        # means within a few of the scores' sds of each other: the competition is real
        mean = rng.normal(size=n) * rng.choice([0.05, 0.5])
        available = rng.random(n) < 0.8
        available[[0, -1]] = True
        if n >= 5:
            sd[2] = 0.0  # a deterministic competitor
            mean[2] = np.median(mean)
        P = choice_probabilities(
            np.tile(mean, (n, 1)), np.tile(sd, (n, 1)), np.tile(available, (n, 1)), np.arange(n)
        )
        assert P[available].sum() == pytest.approx(1.0, abs=1e-9)
        # the likeliest actor, the widest and (for small n) the narrowest
        arms = {int(np.argmax(np.where(available, mean, -np.inf))), n - 1}
        for a in arms if n >= 10 else arms | {0}:
            ref = reference_probability(mean, sd, a, available)
            assert P[a] == pytest.approx(max(ref, np.finfo(float).tiny), abs=1e-9), (ratio, a)


@st.composite
def score_sets(draw):
    n = draw(st.integers(2, 20))
    lanes = draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    sd = np.exp(rng.uniform(np.log(1e-3), 0.0, size=(lanes, n)))
    sd[rng.random((lanes, n)) < 0.15] = 0.0
    mean = rng.normal(size=(lanes, n)) * rng.choice([1e-3, 0.1, 1.0])
    mean[:, -1] = mean[:, 0]  # an exact tie of means
    available = rng.random((lanes, n)) < 0.7
    available[:, 0] = True
    return mean, sd, available


@settings(max_examples=60, deadline=None)
@given(problem=score_sets())
@pytest.mark.slow
def test_thompson_probabilities_sum_to_one_and_lanes_are_independent(problem) -> None:
    mean, sd, available = problem
    R, n = mean.shape
    every = np.stack(
        [choice_probabilities(mean, sd, available, np.full(R, a)) for a in range(n)], axis=1
    )
    total = np.where(available, every, 0.0).sum(axis=1)
    np.testing.assert_allclose(total, 1.0, rtol=0, atol=1e-9)
    assert (every > 0).all() and (every <= 1).all()
    # one lane alone gives the same bits as in the block
    for r in range(R):
        for a in range(n):
            one = choice_probabilities(mean[r : r + 1], sd[r : r + 1], available[r : r + 1], [a])
            assert one[0] == every[r, a]


def test_thompson_probability_of_a_nan_score_is_nan_not_garbage() -> None:
    """A NaN model (e.g. NaN rewards) must not log an arbitrary number the engines accept."""
    mean, sd = np.array([[0.0, 0.1], [0.0, 0.1]]), np.array([[np.nan, 0.2], [0.3, 0.2]])
    p = choice_probabilities(mean, sd, np.ones((2, 2), dtype=bool), np.array([0, 0]))
    assert np.isnan(p[0]) and 0 < p[1] < 1


@pytest.mark.slow
def test_thompson_reported_probability_is_choice_frequency() -> None:
    n = 3
    policy = registry.make("lints", {})
    policy.bind(make_setting(n, 0, 2), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    X = rng.normal(size=(n, 2))
    request = Request(0, np.zeros(0), X, np.ones(n, dtype=bool))
    for a in range(n):
        for _ in range(3):
            policy.update(request, Decision(a), float(a) * 0.2 + rng.normal(scale=0.3))
    decisions = [policy.select(request) for _ in range(20_000)]
    chosen = np.array([dec.actor for dec in decisions])
    for a in range(n):
        reported = [dec.probability for dec in decisions if dec.actor == a]
        if reported:
            # state is fixed, so every report for a is the same number
            assert np.ptp(reported) < 1e-12
            assert reported[0] == pytest.approx(np.mean(chosen == a), abs=0.015)


@pytest.mark.slow
def test_epsilon_greedy_probabilities() -> None:
    n = 4
    policy = registry.make("epsilon_greedy", {"epsilon": 0.3})
    policy.bind(make_setting(n, 0, 1), np.random.default_rng(0))
    X = np.ones((n, 1))
    available = np.array([True, False, True, True])
    request = Request(0, np.zeros(0), X, available)
    policy.update(request, Decision(2), 1.0)  # actor 2 becomes the greedy choice
    decisions = [policy.select(request) for _ in range(20_000)]
    chosen = np.array([dec.actor for dec in decisions])
    assert not np.any(chosen == 1)
    expected = {0: 0.1, 2: 0.8, 3: 0.1}
    for dec in decisions[:50]:
        assert dec.probability == pytest.approx(expected[dec.actor])
    for a, p in expected.items():
        assert np.mean(chosen == a) == pytest.approx(p, abs=0.015)  # ~4.5 binomial sd


# ---------------------------------------------------------------- every policy


def knowledge_for(cls: type, n: int, n_subtasks: int, rng: np.random.Generator):
    table = {
        "success_failure_ratio": rng.uniform(0.5, 3.0, size=(n, n_subtasks)),
        "informed_table": rng.integers(0, 10, size=(n_subtasks, n)).astype(float),
    }
    if not set(cls.requires) <= set(table):
        return None
    return {key: table[key] for key in cls.requires}


@st.composite
def problems(draw):
    n = draw(st.integers(1, 6))
    k = draw(st.integers(0, 3))
    d = draw(st.integers(1, 4))
    n_subtasks = draw(st.integers(1, 3))
    steps = draw(st.integers(1, 25))
    seed = draw(st.integers(0, 2**32 - 1))
    return n, k, d, n_subtasks, steps, seed


def run_stream(policy, setting: Setting, steps: int, seed: int) -> list[Decision]:
    rng = np.random.default_rng(seed)
    n, k, d = setting.n_actors, len(setting.shared_features), len(setting.actor_features)
    decisions = []
    for t in range(steps):
        available = rng.random(n) < 0.6
        available[rng.integers(n)] = True
        request = Request(
            int(rng.integers(setting.n_subtasks)),
            rng.normal(size=k) * rng.choice([1e-3, 1.0, 30.0]),
            rng.normal(size=(n, d)) * rng.choice([1e-3, 1.0, 30.0]),
            available,
            event=t,
            hours=0.5 * t,
        )
        decision = policy.select(request)
        assert isinstance(decision.actor, int)
        assert 0 <= decision.actor < n and available[decision.actor]
        assert 0.0 < decision.probability <= 1.0
        policy.update(request, decision, float(rng.normal(1.0, 1.0)))
        decisions.append(decision)
    return decisions


@pytest.mark.parametrize("name", registry.names())
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(problem=problems())
def test_every_policy_chooses_available_and_rebinds(name: str, problem) -> None:
    n, k, d, n_subtasks, steps, seed = problem
    cls = registry.get(name)
    knowledge = knowledge_for(cls, n, n_subtasks, np.random.default_rng(seed))
    if knowledge is None:
        pytest.skip(f"{name} needs knowledge this test cannot provide")
    setting = make_setting(n, k, d, n_subtasks, knowledge)
    policy = registry.make(name, {})
    policy.bind(setting, np.random.default_rng(seed))
    first = run_stream(policy, setting, steps, seed + 1)
    # bind() resets learnt state and the rng: the same stream gives the same answers
    policy.bind(setting, np.random.default_rng(seed))
    again = run_stream(policy, setting, steps, seed + 1)
    assert [(x.actor, x.probability) for x in first] == [(x.actor, x.probability) for x in again]


@pytest.mark.parametrize("name", registry.names())
def test_every_policy_documents_its_parameters(name: str) -> None:
    cls = registry.get(name)
    doc = inspect.getdoc(cls) or ""
    assert doc.strip().splitlines()[0].strip(), "first docstring line is the summary"
    params = registry.constructor_parameters(cls)
    for pname, default in params.items():
        assert pname in doc, f"{name}: parameter {pname} is not documented"
        assert getattr(registry.make(name, {}), pname) == default
    if name in CONTEXTUAL or name == "klempucb":
        assert "prior" in params
