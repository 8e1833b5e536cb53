"""Off-policy estimators against known answers on synthetic logs (analysis.ope).

Two arms, Bernoulli rewards with means 0.3 and 0.7, logged uniformly unless said
otherwise; the target always picks arm 1, so its value is 0.7. With uniform
logging the importance weight is 2 on arm 1 and 0 on arm 0, so per event
Var(w r) = E[(w r)^2] - 0.7^2 = 4 * 0.5 * 0.7 - 0.49 = 0.91 (IPS), and with a
perfect model Var(DR term) = E[w^2 (r - 0.7)^2] = 4 * 0.5 * 0.21 = 0.42.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from analysis import ope

MEANS = np.array([0.3, 0.7])
R, E = 200, 500  # 100,000 events


def uniform_log(seed: int = 0, runs: int = R, events: int = E):
    rng = np.random.default_rng(seed)
    action = rng.integers(2, size=(runs, events))
    reward = (rng.random((runs, events)) < MEANS[action]).astype(float)
    pscore = np.full((runs, events), 0.5)
    target = np.zeros((runs, events, 2))
    target[..., 1] = 1.0
    return action, reward, pscore, target


def within(value: float, truth: float, per_event_var: float, n: int, k: float = 4.0) -> bool:
    return abs(value - truth) <= k * np.sqrt(per_event_var / n)


def test_ips_is_unbiased_with_the_analytic_variance() -> None:
    action, reward, pscore, target = uniform_log()
    est = ope.estimate(reward, action, pscore, target, resamples=200)["IPS"]
    assert within(est.value, 0.7, 0.91, R * E)
    # the spread of per-run IPS matches Var(w r) / E within 20% (200 runs: chi2 sd ~10%)
    w = ope.importance_weights(target, action, pscore)
    per_run = (w * reward).mean(axis=1)
    assert per_run.var(ddof=1) == pytest.approx(0.91 / E, rel=0.2)
    # the bootstrap interval over runs is about +-1.96 sd of the mean
    assert est.hi - est.lo == pytest.approx(2 * 1.96 * np.sqrt(0.91 / (R * E)), rel=0.25)


def test_snips_is_the_mean_reward_of_the_matched_events() -> None:
    action, reward, pscore, target = uniform_log(1)
    est = ope.estimate(reward, action, pscore, target, resamples=50)["SNIPS"]
    assert est.value == pytest.approx(reward[action == 1].mean(), rel=1e-12)
    assert within(est.value, 0.7, 0.21 / 0.5, R * E)


def test_dr_with_a_perfect_model_has_the_smaller_analytic_variance() -> None:
    action, reward, pscore, target = uniform_log(2)
    q = np.broadcast_to(MEANS, (R, E, 2)).copy()
    table = ope.estimate(reward, action, pscore, target, q, resamples=200)
    assert table["DM"].value == pytest.approx(0.7, abs=1e-12)
    assert within(table["DR"].value, 0.7, 0.42, R * E)
    width_dr = table["DR"].hi - table["DR"].lo
    width_ips = table["IPS"].hi - table["IPS"].lo
    # sd ratio sqrt(0.42 / 0.91) = 0.68
    assert width_dr / width_ips == pytest.approx(np.sqrt(0.42 / 0.91), rel=0.25)


def test_dr_with_a_wrong_model_stays_unbiased_while_dm_does_not() -> None:
    action, reward, pscore, target = uniform_log(3)
    q = np.full((R, E, 2), 0.2)  # wrong for both arms
    table = ope.estimate(reward, action, pscore, target, q, resamples=50)
    assert table["DM"].value == pytest.approx(0.2, abs=1e-12)
    # DR's per-event variance with q = 0.2 on arm 1: E[w^2 (r - 0.2)^2] - 0.5^2 + ...:
    # 4 * 0.5 * (0.7 * 0.64 + 0.3 * 0.04) - (0.7 - 0.2)^2 = 0.67
    assert within(table["DR"].value, 0.7, 0.67, R * E)


def test_clipped_ips_known_answers() -> None:
    action, reward, pscore, target = uniform_log(4)
    loose = ope.estimate(reward, action, pscore, target, clip=2.0, resamples=20)
    assert loose["clipped_IPS"].value == pytest.approx(loose["IPS"].value, rel=1e-12)
    tight = ope.estimate(reward, action, pscore, target, clip=1.0, resamples=20)
    # min(w, 1) r = r on arm 1: E = 0.5 * 0.7, per-event variance 0.35 - 0.35^2
    assert within(tight["clipped_IPS"].value, 0.35, 0.35 - 0.35**2, R * E)


def test_ess_formula() -> None:
    assert ope.kish_ess(np.array([2.0, 0.0, 2.0, 0.0])) == pytest.approx(2.0)
    assert ope.kish_ess(np.ones(7)) == pytest.approx(7.0)
    assert ope.kish_ess(np.array([10.0, 0.0, 0.0, 0.0])) == pytest.approx(1.0)
    assert ope.kish_ess(np.zeros(3)) == 0.0
    action, reward, pscore, target = uniform_log(5, runs=4, events=100)
    table = ope.estimate(reward, action, pscore, target, np.zeros((4, 100, 2)), resamples=20)
    # weights 2 on the n1 arm-1 events: ESS = (2 n1)^2 / (4 n1) = n1
    assert table["IPS"].ess == pytest.approx((action == 1).sum())
    assert table["DM"].ess == pytest.approx(400)


@pytest.mark.slow
def test_bootstrap_over_runs_covers_about_95_percent() -> None:
    """200 independent logs of 20 runs: the IPS interval covers 0.7 in 88% to 99% of them
    (binomial sd 1.5% around 95%; the percentile bootstrap of 20 clusters runs a little low)."""
    covered = 0
    for seed in range(200):
        action, reward, pscore, target = uniform_log(100 + seed, runs=20, events=50)
        covered += ope.estimate(reward, action, pscore, target, resamples=400, seed=seed)[
            "IPS"
        ].covers(0.7)
    assert 0.88 <= covered / 200 <= 0.99


def test_one_run_gives_no_interval() -> None:
    action, reward, pscore, target = uniform_log(6, runs=1, events=100)
    est = ope.estimate(reward, action, pscore, target)["IPS"]
    assert np.isfinite(est.value) and np.isnan(est.lo) and np.isnan(est.hi)


def test_ridge_reward_model_recovers_a_linear_truth() -> None:
    rng = np.random.default_rng(8)
    Rr, Ee, A = 10, 300, 3
    features = rng.normal(size=(Rr, Ee, A, 2))
    subtask = rng.integers(2, size=(Rr, Ee))
    action = rng.integers(A, size=(Rr, Ee))
    theta = rng.normal(size=(2, A, 3))  # intercept, two slopes
    truth = theta[subtask][..., 0] + (features * theta[subtask][..., 1:]).sum(-1)
    y = np.take_along_axis(truth, action[..., None], axis=-1)[..., 0]
    q = ope.ridge_reward_model(features, subtask, action, y, n_subtasks=2, lam=1e-9)
    assert np.allclose(q, truth, atol=1e-6)


class _Fixed:
    def __init__(self, arm: int):
        self.arm, self.learnt = arm, 0

    def choose(self, event: int) -> int:
        return self.arm

    def learn(self, event: int, reward: float) -> None:
        self.learnt += 1


def test_replay_under_uniform_logging_keeps_every_match() -> None:
    action, reward, pscore, _ = uniform_log(9, runs=50, events=400)
    made: list[_Fixed] = []

    def make(r: int) -> _Fixed:
        made.append(_Fixed(1))
        return made[-1]

    result = ope.replay(make, action, pscore, reward, resamples=50)
    assert (result.accepted == (action == 1)).all()
    assert result.estimates["reward"].value == pytest.approx(reward[action == 1].mean())
    # the target learns from, and only from, the accepted events
    assert sum(t.learnt for t in made) == result.accepted.sum()


def test_replay_rejection_sampling_corrects_non_uniform_logging() -> None:
    """x in {0, 1}; P(a=1 | x) = 0.2 or 0.8; means m(x, a) below. Target: arm 1, value
    (0.4 + 0.9) / 2 = 0.65. Plain matching over-weights x = 1: (0.2 * 0.4 + 0.8 * 0.9) = 0.8."""
    rng = np.random.default_rng(10)
    runs, events = 100, 1000
    x = rng.integers(2, size=(runs, events))
    p1 = np.where(x == 1, 0.8, 0.2)
    action = (rng.random((runs, events)) < p1).astype(int)
    m = np.array([[0.2, 0.4], [0.5, 0.9]])
    reward = (rng.random((runs, events)) < m[x, action]).astype(float)
    pscore = np.where(action == 1, p1, 1 - p1)
    fixed = ope.replay(lambda r: _Fixed(1), action, pscore, reward, resamples=50)
    plain = ope.replay(lambda r: _Fixed(1), action, pscore, reward, rejection=False, resamples=50)
    kept = fixed.accepted.sum()
    assert fixed.p_min == pytest.approx(0.2)
    assert kept == pytest.approx(0.2 * runs * events, rel=0.03)  # p_min of every event
    assert within(fixed.estimates["reward"].value, 0.65, 0.65 * 0.35 + 0.0625, kept)
    assert plain.estimates["reward"].value == pytest.approx(0.8, abs=0.01)


def small_ledger() -> pd.DataFrame:
    rng = np.random.default_rng(11)
    n = 60
    return pd.DataFrame(
        {
            "run": np.repeat([0, 1], n // 2),
            "policy": "eg",
            "event": np.tile(np.arange(n // 2), 2),
            "subtask": rng.choice(["navigate", "manipulate"], n),
            "actor": rng.choice(["Hab-1", "Hab-2", "Earth-1"], n),
            "probability": rng.uniform(0.05, 1.0, n),
            "reward": rng.normal(size=n),
            "z_season": rng.normal(size=n),
            "z_light": rng.uniform(size=n),
        }
    )


def test_obp_export_has_the_bandit_feedback_layout_and_round_trips() -> None:
    ledger = small_ledger()
    actors, subtasks = ["Hab-1", "Hab-2", "Earth-1"], ["navigate", "manipulate"]
    fb = ope.to_obp(ledger, actor_names=actors, subtask_names=subtasks)
    assert fb["n_rounds"] == 60 and fb["n_actions"] == 3
    assert fb["action"].dtype.kind == "i" and fb["action"].max() < 3
    assert fb["context"].shape == (60, 2 + 2)  # z_season, z_light, one-hot subtask
    assert fb["action_context"].shape == (3, 3)
    assert (fb["position"] == 0).all()
    np.testing.assert_array_equal(fb["pscore"], ledger["probability"])
    back = ope.from_obp(fb)
    pd.testing.assert_frame_equal(back[ledger.columns.tolist()], ledger, check_dtype=False)
    again = ope.to_obp(back, actor_names=actors, subtask_names=subtasks)
    for key in ("action", "reward", "pscore", "context", "action_context"):
        np.testing.assert_array_equal(again[key], fb[key])


def test_obp_export_refuses_an_ambiguous_policy_and_flattens_actor_contexts() -> None:
    two = pd.concat([small_ledger(), small_ledger().assign(policy="other")])
    with pytest.raises(ValueError, match="name one"):
        ope.to_obp(two)
    ctx = np.arange(60 * 3 * 2, dtype=float).reshape(60, 3, 2)
    fb = ope.to_obp(two, policy="other", actor_contexts=ctx)
    assert fb["context"].shape[1] == 2 + 2 + 6
    np.testing.assert_array_equal(fb["context"][:, -6:], ctx.reshape(60, 6))


def test_obp_cross_check_if_installed() -> None:
    obp_ope = pytest.importorskip("obp.ope")
    action, reward, pscore, target = uniform_log(12, runs=2, events=500)
    n = action.size
    q = np.broadcast_to(MEANS, (2, 500, 2)).copy() + 0.05
    ours = ope.estimate(reward, action, pscore, target, q, resamples=10)
    kw = {
        "reward": reward.ravel(),
        "action": action.ravel(),
        "pscore": pscore.ravel(),
        "action_dist": target.reshape(n, 2, 1),
        "position": np.zeros(n, dtype=int),
    }
    ips = obp_ope.InverseProbabilityWeighting().estimate_policy_value(**kw)
    snips = obp_ope.SelfNormalizedInverseProbabilityWeighting().estimate_policy_value(**kw)
    dr = obp_ope.DoublyRobust().estimate_policy_value(
        **kw, estimated_rewards_by_reg_model=q.reshape(n, 2, 1)
    )
    assert ours["IPS"].value == pytest.approx(ips, rel=1e-12)
    assert ours["SNIPS"].value == pytest.approx(snips, rel=1e-12)
    assert ours["DR"].value == pytest.approx(dr, rel=1e-12)


def test_a_fixed_target_replays_from_choices_drawn_from_its_probabilities() -> None:
    p = np.broadcast_to(np.array([0.1, 0.0, 0.6, 0.3]), (50, 400, 4))
    chosen = ope.draw_choices(p, seed=1)
    freq = np.bincount(chosen.ravel(), minlength=4) / chosen.size
    np.testing.assert_allclose(freq, [0.1, 0.0, 0.6, 0.3], atol=4 * np.sqrt(0.25 / chosen.size))
    target = ope.FixedChoices(chosen[0])
    assert [target.choose(e) for e in range(3)] == chosen[0, :3].tolist()


def test_kish_ess_of_huge_weights_does_not_overflow():
    assert ope.kish_ess(np.array([1e300, 1e300, 0.0])) == pytest.approx(2.0)
    assert ope.kish_ess(np.array([1e200, 1e100])) == pytest.approx(1.0)


def test_overflowing_weight_names_the_largest():
    assert ope.overflowing_weight(np.ones((3, 4))) is None
    w = np.ones((3, 4))
    w[2, 1] = 1e300
    assert ope.overflowing_weight(w) == (2, 1)
    w[0, 3] = np.inf
    assert ope.overflowing_weight(w) == (0, 3)
