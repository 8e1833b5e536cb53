"""KL-empirical UCB: the dual solver against brute force, and the policy on Bernoulli arms."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize

from policies.base import Decision, Request, Setting
from policies.klucb import KLEmpUCB, KLLanes, kl_upper_bound, kl_upper_bounds


def brute_force(p: np.ndarray, v: np.ndarray, eps: float) -> float:
    """max q.v s.t. KL(p||q) <= eps over the simplex, by SLSQP from several starts."""
    K = len(v)
    mask = p > 0

    def kl(q: np.ndarray) -> float:
        return float(np.sum(p[mask] * np.log(p[mask] / q[mask])))

    best = -np.inf
    starts = [0.5 * p + 0.5 / K, np.full(K, 1.0 / K), 0.5 * p + 0.5 * np.eye(K)[-1]]
    for q0 in starts:
        res = minimize(
            lambda q: -q @ v,
            q0,
            method="SLSQP",
            bounds=[(1e-15, 1.0)] * K,
            constraints=[
                {"type": "eq", "fun": lambda q: q.sum() - 1.0},
                {"type": "ineq", "fun": lambda q: eps - kl(q)},
            ],
            options={"ftol": 1e-15, "maxiter": 1000},
        )
        if kl(res.x) <= eps + 1e-9 and abs(res.x.sum() - 1.0) < 1e-9:
            best = max(best, -res.fun)
    return best


def random_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, float]:
    K = int(rng.integers(4, 7))
    v = np.sort(rng.uniform(0.0, 2.5, K))
    v[-1] = 2.5
    p = rng.dirichlet(np.ones(K))
    if rng.random() < 0.5:
        p[-1] = 0.0  # the boundary case of the dual: no mass on the maximum
    if rng.random() < 0.3:
        p[rng.integers(K - 1)] = 0.0
    return v, p / p.sum(), float(rng.choice([0.005, 0.05, 0.3, 1.0, 3.0]))


@pytest.mark.slow
def test_index_matches_brute_force() -> None:
    rng = np.random.default_rng(20130601)
    boundary_seen = interior_seen = 0
    for _ in range(30):
        v, p, eps = random_case(rng)
        U = kl_upper_bound(p, v, eps)
        _, mu = kl_upper_bounds(p[None, :], v, np.array([eps]))
        boundary_seen += int(np.isnan(mu[0]))
        interior_seen += int(not np.isnan(mu[0]))
        # SLSQP is accurate to ~1e-9 here; the dual solver to ~1e-12
        assert abs(U - brute_force(p, v, eps)) < 1e-6
    assert boundary_seen > 3 and interior_seen > 3  # both regimes were exercised


def test_closed_form_cases() -> None:
    v = np.array([0.0, 1.0, 2.0])
    # point mass below M: all spare mass moves to M, U = M - (M - v) e^-eps
    assert kl_upper_bound(np.array([0.0, 1.0, 0.0]), v, 0.5) == pytest.approx(2.0 - np.exp(-0.5))
    assert kl_upper_bound(np.array([0.0, 0.0, 1.0]), v, 0.5) == 2.0
    p = np.array([0.2, 0.5, 0.3])
    assert kl_upper_bound(p, v, 0.0) == pytest.approx(p @ v)
    # monotone in the radius, below M
    bounds = [kl_upper_bound(p, v, e) for e in (0.01, 0.1, 1.0, 10.0)]
    assert np.all(np.diff(bounds) > 0) and bounds[-1] < 2.0


def test_warm_started_solver_agrees_with_cold() -> None:
    rng = np.random.default_rng(7)
    v = np.append((np.arange(50) + 0.5) * 0.05, 2.5)
    P = rng.dirichlet(np.full(51, 0.3), size=30)
    P[:, -1] = 0.0
    P /= P.sum(axis=1, keepdims=True)
    eps = rng.uniform(0.001, 2.0, 30)
    U, mu = kl_upper_bounds(P, v, eps)
    for factor in (0.5, 0.999, 1.001, 3.0):
        warm, _ = kl_upper_bounds(P, v, eps * factor, mu_start=mu)
        cold, _ = kl_upper_bounds(P, v, eps * factor)
        np.testing.assert_allclose(warm, cold, rtol=0, atol=1e-10)


def setting(n: int) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=("s0", "s1"),
        shared_features=("z0",),
        actor_features=("x0",),
    )


def test_bernoulli_arms_best_arm_dominates() -> None:
    means = np.array([0.2, 0.45, 0.8, 0.5])
    policy = KLEmpUCB(reward_max=1.0)
    policy.bind(setting(len(means)), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    available = np.ones(len(means), dtype=bool)
    chosen = []
    for t in range(3000):
        request = Request(0, np.zeros(1), np.zeros((len(means), 1)), available, event=t)
        decision = policy.select(request)
        assert decision.probability == 1.0
        reward = float(rng.random() < means[decision.actor])
        policy.update(request, decision, reward)
        chosen.append(decision.actor)
    chosen = np.array(chosen)
    assert sorted(chosen[: len(means)]) == list(range(len(means)))  # each untried arm first
    # c = 5 explores a lot; still the best arm dominates the end of the run
    assert np.mean(chosen[-500:] == 2) > 0.8
    assert np.mean(chosen[:500] == 2) < np.mean(chosen[-500:] == 2)


def test_index_matches_definition_and_discretisation() -> None:
    policy = KLEmpUCB(c=2.0, reward_max=2.5, bins=5)
    policy.bind(setting(2), np.random.default_rng(0))
    available = np.ones(2, dtype=bool)
    request = Request(1, np.zeros(1), np.zeros((2, 1)), available)
    for r in (-1.0, 0.1, 0.6, 2.5, 7.0, 1.3):  # clipped to [0, 2.5], bins of width 0.5
        policy.update(request, Decision(0), r)
    policy.update(request, Decision(1), 1.0)
    np.testing.assert_array_equal(policy.counts[1, 0], [2, 1, 1, 0, 2, 0])
    np.testing.assert_allclose(policy.support, [0.25, 0.75, 1.25, 1.75, 2.25, 2.5])
    policy.select(request)
    t = 8  # 7 rewards told, plus one
    p = policy.counts[1, 0] / 6
    expected = kl_upper_bound(p, policy.support, 2.0 * np.log(t) / 6)
    assert policy.last_scores[0] == pytest.approx(expected, abs=1e-10)
    # the other subtask bandit has learnt nothing: untried actors first
    assert policy.select(Request(0, np.zeros(1), np.zeros((2, 1)), available)).actor == 0


# --- the solver against the simpler implementation it replaced ----------------
# Copied verbatim from policies/klucb.py before the dense rewrite (sparse layout,
# np.bincount sums, the whole interior set every iteration): an oracle for every
# regime of the solver. The two give the same bits on the machines this was written
# on, but that is not guaranteed on every CPU (a last bit of a vectorised log may
# differ), so they are compared to a tolerance: a last-bit difference can move the
# Newton stop by one step, which moves mu - M by at most rtol = 1e-9 of itself.


def _reference_kl_upper_bounds(
    P: np.ndarray,
    v: np.ndarray,
    eps: np.ndarray,
    mu_start: np.ndarray | None = None,
    rtol: float = 1e-9,
    max_iter: int = 200,
) -> tuple[np.ndarray, np.ndarray]:
    """KL upper confidence bounds of several distributions on one support.

    Args:
        P: distributions, shape ``(n, K)`` (rows sum to 1), on the support ``v``.
        v: support values, shape ``(K,)``, strictly increasing; ``v[-1]`` is the
            upper bound ``M`` of the rewards (its mass may be zero).
        eps: KL radii, shape ``(n,)``; ``eps <= 0`` gives the empirical mean.
        mu_start: optional starting points of the dual variable (a previous
            solution, from the second return value); ``nan`` entries are ignored.
        rtol: the iteration stops once a Newton step moves ``mu - M`` by less than
            this fraction (the error left is then of the order of its square).
        max_iter: cap on iterations (the bracket guarantees progress regardless).

    Returns:
        ``(U, mu)``: the bounds and the dual solutions ``mu*`` (``nan`` where the
        bound is closed-form: boundary case, zero radius or all mass on ``M``).
    """
    P = np.atleast_2d(np.asarray(P, dtype=float))
    v = np.asarray(v, dtype=float)
    eps = np.broadcast_to(np.asarray(eps, dtype=float), P.shape[:1])
    n = P.shape[0]
    M = v[-1]
    # Sparse layout: only the (row, support point) pairs that carry mass, in row
    # then support order. Sums per row are np.bincount over that list, which adds
    # strictly in order: the result equals the dense sum (zero terms change no
    # bit) and each row is independent of the other rows and of their number, so
    # many runs can share one call (policies.lanes) and an empirical distribution
    # with few occupied bins costs little.
    # flatnonzero of a boolean mask is several times faster than nonzero of floats
    flat = np.flatnonzero(P.ravel() != 0.0)
    rows, cols = np.divmod(flat, P.shape[1])
    p = P.ravel()[flat]
    gap = M - v[cols]  # >= 0, zero only at the support point M

    def row_sum(values: np.ndarray, which: np.ndarray = rows, size: int = n) -> np.ndarray:
        return np.bincount(which, weights=values, minlength=size)

    mean = row_sum(p * v[cols])
    U = mean.copy()
    mu = np.full(n, np.nan)
    below = gap > 0
    pM = row_sum(np.where(below, 0.0, p))
    with np.errstate(divide="ignore"):
        safe_gap = np.where(below, gap, 1.0)
        A_M = row_sum(np.where(below, p * np.log(safe_gap), 0.0))
        B_M = row_sum(np.where(below, p / safe_gap, 0.0))
        f_M = np.where(pM > 0, np.inf, A_M + np.log(B_M))
    positive = eps > 0
    at_top = positive & (pM >= 1.0)
    U[at_top] = M
    boundary = positive & ~at_top & (f_M <= eps)
    U[boundary] = M - np.exp(A_M[boundary] - eps[boundary])
    is_interior = positive & ~at_top & ~boundary
    interior = np.flatnonzero(is_interior)
    if interior.size == 0:
        return U, mu

    m = interior.size
    position = np.cumsum(is_interior) - 1  # row -> index among interior rows
    keep = is_interior[rows]
    ri, pi, gi, vi = position[rows[keep]], p[keep], gap[keep], v[cols[keep]]
    ei = eps[interior]
    # start: the asymptotic root f(mu) ~ var / (2 (mu - mean)^2), or the caller's
    var = row_sum(pi * (vi * vi), ri, m) - mean[interior] ** 2
    s = mean[interior] + np.sqrt(np.maximum(var, 0.0) / (2.0 * ei)) - M
    s = np.maximum(s, 1e-3 * (M - v[0]))
    if mu_start is not None:
        start = np.asarray(mu_start, dtype=float)[interior] - M
        good = np.isfinite(start) & (start > 0)
        s = np.where(good, start, s)
    lo = np.zeros_like(s)  # f(M + lo) > eps: true at 0 for interior rows
    hi = np.full_like(s, np.inf)
    active = np.ones(m, dtype=bool)
    for _ in range(max_iter):
        Y = s[ri] + gi
        W = pi / Y
        B = row_sum(W, ri, m)
        C = row_sum(W / Y, ri, m)
        g = row_sum(pi * np.log(Y), ri, m) + np.log(B) - ei
        hi = np.where(active & (g < 0), np.minimum(hi, s), hi)
        lo = np.where(active & (g > 0), np.maximum(lo, s), lo)
        fp = B - C / B  # < 0 unless p is a point mass, excluded above
        with np.errstate(divide="ignore", invalid="ignore"):
            new = s - g / fp
        bad = ~((new > lo) & (new < hi))
        if bad.any():
            finite_hi = np.isfinite(hi)
            with np.errstate(invalid="ignore"):
                geometric = np.sqrt(lo * np.where(finite_hi, hi, 1.0))
            bisect = np.where(lo > 0, np.where(hi > 4 * lo, geometric, 0.5 * (lo + hi)), 1e-3 * hi)
            new = np.where(bad, np.where(finite_hi, bisect, 4.0 * s), new)
        done = (np.abs(new - s) <= rtol * new) | (g == 0)
        s = np.where(active, new, s)
        active &= ~done
        if not active.any():
            break
    W = pi / (s[ri] + gi)
    # sum q_i v_i with q = W / sum W: no cancellation, unlike mu - 1/B
    U[interior] = row_sum(W * vi, ri, m) / row_sum(W, ri, m)
    mu[interior] = M + s
    return U, mu


class _ReferenceLanes:
    """The lane code as it was before the stats cache, on the reference solver."""

    def __init__(self, setting: Setting, R: int, c: float, reward_max: float, bins: int):
        S, n = setting.n_subtasks, setting.n_actors
        self.c, self.reward_max, self.bins = c, float(reward_max), bins
        width = self.reward_max / bins
        self.support = np.append((np.arange(bins) + 0.5) * width, self.reward_max)
        self.counts = np.zeros((R, S, n, bins + 1))
        self.pulls = np.zeros((R, S, n), dtype=np.int64)
        self.t = np.ones((R, S), dtype=np.int64)
        self.mu = np.full((R, S, n), np.nan)  # previous dual solutions, warm starts
        self.last_scores = np.full((R, n), np.inf)
        self.rr = np.arange(R)

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        rr, j = self.rr, subtasks
        pulls = self.pulls[rr, j]  # (R, n)
        if available is None:
            available = np.ones(pulls.shape, dtype=bool)
        untried = available & (pulls == 0)
        exploring = untried.any(axis=1)
        scores = np.where(untried, np.inf, -np.inf)
        actors = untried.argmax(axis=1)  # lowest-index untried available actor
        known = np.flatnonzero(~exploring)
        if known.size:
            jk = j[known]
            N = pulls[known].astype(float)  # (m, n), all >= 1 where available
            N_safe = np.maximum(N, 1.0)
            P = self.counts[known, jk] / N_safe[..., None]
            eps = self.c * np.log(self.t[known, jk])[:, None] / N_safe
            n_actors = N.shape[1]
            U, mu = _reference_kl_upper_bounds(
                P.reshape(-1, P.shape[-1]),
                self.support,
                eps.reshape(-1),
                mu_start=self.mu[known, jk].reshape(-1),
            )
            U = U.reshape(-1, n_actors)
            tried = N > 0
            self.mu[known, jk] = np.where(tried, mu.reshape(-1, n_actors), self.mu[known, jk])
            U = np.where(available[known], U, -np.inf)
            scores[known] = U
            # ties: lowest index (argmax returns the first maximum)
            actors[known] = U.argmax(axis=1)
        self.last_scores = scores
        return actors, np.ones(len(actors))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        rr, j, a = self.rr, subtasks, actors
        r = np.clip(np.asarray(rewards, dtype=float), 0.0, self.reward_max)
        i = np.minimum((r * self.bins / self.reward_max).astype(np.int64), self.bins - 1)
        self.counts[rr, j, a, i] += 1.0
        self.pulls[rr, j, a] += 1
        self.t[rr, j] += 1


def random_block(rng: np.random.Generator, n: int, K: int) -> tuple[np.ndarray, ...]:
    """Distributions, support and radii mixing every regime of the solver."""
    if rng.random() < 0.5:
        v = np.append((np.arange(K - 1) + 0.5) * (2.5 / (K - 1)), 2.5)  # the policy's
    else:
        v = np.sort(rng.choice(np.linspace(-3.0, 4.0, 400), K, replace=False))
    P = rng.dirichlet(np.full(K, rng.choice([0.05, 0.3, 1.0, 5.0])), size=n)
    P[rng.random((n, K)) < rng.uniform(0.0, 0.8)] = 0.0
    kind = rng.integers(0, 7, n)
    P[kind == 0, -1] = 0.0  # no mass on M: boundary or interior
    P[kind == 1] = np.eye(K)[rng.integers(0, K - 1, (kind == 1).sum())]  # point mass below M
    P[kind == 2] = np.eye(K)[-1]  # all mass on M
    P[kind == 3] = 0.0  # an actor never tried (its row is all zero)
    counts = rng.integers(0, 40, (n, K)) * (rng.random((n, K)) < 0.4)
    empirical = counts.sum(axis=1) > 0
    P[(kind == 4) & empirical] = (counts / np.maximum(counts.sum(1), 1)[:, None])[
        (kind == 4) & empirical
    ]
    sums = P.sum(axis=1, keepdims=True)
    P = np.where(sums > 0, P / np.where(sums > 0, sums, 1.0), 0.0)
    eps = rng.choice([0.0, -0.5, 1e-12, 1e-3, 0.05, 0.3, 1.0, 5.0, 60.0], n)
    eps = np.where(rng.random(n) < 0.5, rng.uniform(1e-4, 3.0, n), eps)
    return P, v, eps


def reference(
    P: np.ndarray, v: np.ndarray, eps: np.ndarray, **kwargs
) -> tuple[np.ndarray, np.ndarray]:
    """The reference, except that a call in which no row has any mass gets one row
    with mass added (and dropped again): there np.bincount over no entries made the
    reference's ``U`` integer, truncating the bounds of the empty rows; with any
    other row beside them it gives them the values the new code does."""
    if P.any():
        return _reference_kl_upper_bounds(P, v, eps, **kwargs)
    P1 = np.vstack([P, np.eye(P.shape[1])[:1]])
    eps1 = np.append(eps, 1.0)
    if kwargs.get("mu_start") is not None:
        kwargs = {**kwargs, "mu_start": np.append(kwargs["mu_start"], np.nan)}
    U, mu = _reference_kl_upper_bounds(P1, v, eps1, **kwargs)
    return U[:-1], mu[:-1]


#: how far the solver may be from the reference (see above): relative, on U and mu
SOLVER_RTOL = 1e-8


def assert_close(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray]) -> None:
    """The same bounds and dual solutions to ``SOLVER_RTOL``, and the same closed forms."""
    assert got[0].dtype == want[0].dtype == float and got[1].dtype == want[1].dtype == float
    for g, w in zip(got, want, strict=True):
        np.testing.assert_allclose(g, w, rtol=SOLVER_RTOL, atol=0.0, equal_nan=True)


def assert_same(got: tuple[np.ndarray, np.ndarray], want: tuple[np.ndarray, np.ndarray]) -> None:
    """The same bits: for one implementation's rows alone and among others."""
    assert np.array_equal(got[0], want[0], equal_nan=True)
    assert np.array_equal(got[1], want[1], equal_nan=True)


@pytest.mark.slow
def test_solver_matches_reference() -> None:
    rng = np.random.default_rng(20240601)
    regimes = np.zeros(3, dtype=int)  # closed form, Newton, warm-started Newton
    with np.errstate(all="ignore"):  # the junk warm starts warn in both
        for trial in range(400):
            n = int(rng.choice([1, 1, 2, 3, 7, 40, 300]))
            K = int(rng.choice([2, 3, 5, 12, 51]))
            P, v, eps = random_block(rng, n, K)
            kwargs = {}
            if trial % 7 == 0:
                kwargs = {
                    "rtol": float(rng.choice([0.0, 1e-3, 1e-12])),
                    "max_iter": int(rng.choice([0, 1, 3, 50])),
                }
            want = reference(P, v, eps, **kwargs)
            assert_close(kl_upper_bounds(P, v, eps, **kwargs), want)
            regimes[0] += int(np.isnan(want[1]).sum())
            regimes[1] += int(np.isfinite(want[1]).sum())
            # warm starts: a previous solution at another radius, or junk to ignore
            start = want[1] * rng.choice([1.0, 1.0 + 1e-9, 0.9, 1.5], n)
            start[rng.random(n) < 0.2] = rng.choice([np.nan, -1.0, v[-1], v[-1] + 1e-300, 1e6])
            eps2 = eps * rng.choice([0.5, 0.999, 1.0, 2.0], n)
            want = reference(P, v, eps2, mu_start=start, **kwargs)
            assert_close(kl_upper_bounds(P, v, eps2, mu_start=start, **kwargs), want)
            regimes[2] += int(np.isfinite(want[1]).sum())
    assert regimes.min() > 500  # every regime was exercised


def test_solver_rows_are_independent() -> None:
    """A row's bits do not depend on the other rows of the call (nor on their number)."""
    rng = np.random.default_rng(3)
    P, v, eps = random_block(rng, 60, 51)
    U, mu = kl_upper_bounds(P, v, eps)
    for rows in (slice(0, 1), slice(5, 7), slice(10, 13), slice(None, None, 2)):
        got = kl_upper_bounds(P[rows], v, eps[rows])
        assert_same(got, (U[rows], mu[rows]))


@pytest.mark.slow
def test_solver_unsafe_dual_values_match_reference() -> None:
    """Huge supports, and radii so small that mu - M overflows: zero masses are zeroed."""
    rng = np.random.default_rng(11)
    with np.errstate(all="ignore"):
        for _ in range(25):
            P, v, eps = random_block(rng, 20, 6)
            for scale in (1e160, 1e-160):
                want = reference(P, v * scale, eps)
                assert_close(kl_upper_bounds(P, v * scale, eps), want)
            tiny = np.full(20, 1e-320)
            assert_close(kl_upper_bounds(P, v, tiny), reference(P, v, tiny))


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.slow
def test_lanes_match_reference(seed: int) -> None:
    """The cached per-distribution sums and flat indexing change no decision, and the
    scores and mu only within the solver's tolerance."""
    rng = np.random.default_rng(seed)
    R, S, n = 9, 3, 4
    setting_ = Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=tuple(f"s{j}" for j in range(S)),
        shared_features=("z0",),
        actor_features=("x0",),
    )
    fast = KLLanes(setting_, R, 2.0, 2.5, 12)
    reference = _ReferenceLanes(setting_, R, 2.0, 2.5, 12)
    means = rng.uniform(0.3, 2.2, (R, S, n))
    for event in range(400):
        j = rng.integers(0, S, R)
        available = rng.random((R, n)) < 0.8 if event % 3 else None
        if available is not None:
            available[np.arange(R), rng.integers(0, n, R)] = True
        a_fast, _ = fast.select_lanes(j, None, None, event, 0.0, available)
        a_ref, _ = reference.select_lanes(j, None, None, event, 0.0, available)
        assert np.array_equal(a_fast, a_ref)
        np.testing.assert_allclose(fast.last_scores, reference.last_scores, rtol=SOLVER_RTOL)
        rewards = means[np.arange(R), j, a_ref] + rng.normal(0.0, 0.6, R)
        fast.update_lanes(j, None, None, a_fast, rewards)
        reference.update_lanes(j, None, None, a_ref, rewards)
    np.testing.assert_allclose(fast.mu, reference.mu, rtol=SOLVER_RTOL, equal_nan=True)
    assert np.array_equal(fast.counts, reference.counts)
