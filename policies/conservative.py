"""Conservative LinUCB: Kazerouni, Ghavamzadeh, Abbasi-Yadkori and Van Roy, "Conservative
contextual linear bandits", NeurIPS 2017, in its form for a baseline whose rewards are
not known in advance (their section 4, CLUCB2).

The learner is a linear bandit on one block feature vector: actor ``a`` at a request of
subtask type ``j`` has the features ``phi = [z, x_a]`` (plus a constant 1 if
``intercept``) in block ``(j, a)`` and zeros elsewhere, so the design matrix
``V = lambda_ I + sum phi phi^T`` is block diagonal, one ridge model ``A_(j,a)``,
``theta_(j,a)`` per type and actor (:class:`policies.linucb.RidgeLanes`). Its confidence
set is the ellipsoid ``C = {theta : ||theta - theta_hat||_V <= beta}``, whose optimistic
action is disjoint LinUCB's (score ``phi . theta_hat + beta ||phi||_(A^-1)``), and whose
pessimistic value of a linear functional ``v . theta`` (``v`` any vector over the
blocks) is ``v . theta_hat - beta sqrt(sum_blocks v_c^T A_c^-1 v_c)``.

The constraint of the paper: after every request ``t`` the policy's cumulative
(expected) reward is at least ``1 - alpha`` times the baseline's over the same requests,

    sum_(i <= t) r_(a_i)  >=  (1 - alpha) sum_(i <= t) r_(b_i),

where ``b_i`` is the baseline's choice at request ``i``. Let ``S`` be the requests where
the learner's action was played and ``K`` those where the baseline's was and its reward
has been observed (``P``: played, reward still pending under delayed feedback). The
constraint is ``sum_S (r_a - (1 - alpha) r_b) + alpha sum_K r_b + alpha sum_P r_b >= 0``.
The rewards of ``S`` and ``P`` are unknown and enter one functional ``v``: ``+phi_a`` on
the learner's block, ``-(1 - alpha) phi_b`` on the baseline's for each request of ``S``,
``+alpha phi_b`` for each of ``P``; those of ``K`` are the observed rewards. At each
request the learner's optimistic choice ``a'`` is played when

    min_(theta in C) theta . (v + phi_(a') - (1 - alpha) phi_(b_t))  +  alpha sum_K r_obs  >= 0

(one joint minimum, which is at least the paper's minimum of the learner's part minus the
maximum of the baseline's, so it is valid whenever theirs is), and the baseline's ``b_t``
otherwise; when ``a' = b_t`` the request counts as the baseline's. Every observed reward,
the baseline's included, trains the model. Rewards of this model are non-negative in
expectation (benefit >= 0, cost > 0, weights in [0, 1]); noisy observations may be
negative and enter ``K`` as observed, which is an unbiased estimate of its sum.
"""

from __future__ import annotations

import numpy as np

from policies.base import Decision, Request, Setting
from policies.lanes import OneLane, lanes_of
from policies.linucb import RidgeLanes, masked_argmax
from policies.registry import get, is_deterministic, names, register
from policies.warmstart import LearningSelector, PriorSpec


def block_features(z: np.ndarray, contexts: np.ndarray, intercept: bool) -> np.ndarray:
    """``[z, x_a]`` (plus a 1 if ``intercept``) for every lane and actor, ``(R, n, k + d)``."""
    contexts = np.asarray(contexts, dtype=float)
    R, n = contexts.shape[:2]
    z = np.asarray(z, dtype=float).reshape(R, -1)
    parts = [np.broadcast_to(z[:, None, :], (R, n, z.shape[1])), contexts]
    if intercept:
        parts.append(np.ones((R, n, 1)))
    return np.concatenate(parts, axis=-1)


def fixed_baseline(name: str) -> type:
    """The selector class ``name``, refused unless it is a fixed, deterministic policy."""
    if name not in names():
        raise ValueError(f"baseline {name!r} is not a registered policy")
    cls = get(name)
    if issubclass(cls, LearningSelector) or not is_deterministic(cls):
        raise ValueError(
            f"baseline {name!r} must be a fixed policy whose every choice has probability 1 "
            "(informed_static, uninformed_static, or a plugin declaring deterministic = True)"
        )
    return cls


@register("conservative_linucb")
class ConservativeLinUCB(OneLane, LearningSelector):
    """Conservative LinUCB (Kazerouni et al. 2017, CLUCB2): the baseline unless it is safe.

    Plays the baseline policy's choice unless a pessimistic bound on its own cumulative
    reward minus ``1 - alpha`` times the baseline's over the same requests stays >= 0
    (module docstring: the functional, the confidence set and the bookkeeping under
    delayed feedback); then plays disjoint LinUCB's optimistic choice on ``[z, x_a]`` per
    subtask type. The baseline's rewards are never told in advance: those of its plays
    are observed, the others estimated by the model. The baseline gets the same
    knowledge as when it runs alone (``informed_static``'s table from the omniscient
    pass). Deterministic (probability 1). Runs in lanes.

    Parameters:
        alpha: the share of the baseline's cumulative reward the policy may lose, in
            [0, 1], default 0.1.
        baseline: a registered fixed, deterministic policy, default ``informed_static``.
        beta: radius of the confidence ellipsoid (LinUCB's alpha), default 1.0.
        lambda_: ridge regularisation (``A = lambda_ I`` before any data), default 1.0.
        intercept: append a constant 1 to the features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    deterministic = True
    # the class may need either table: which one is the baseline's, set per instance
    requires = frozenset({"informed_table", "success_failure_ratio"})

    def __init__(
        self,
        alpha: float = 0.1,
        baseline: str = "informed_static",
        beta: float = 1.0,
        lambda_: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
    ):
        self.requires = fixed_baseline(baseline).requires
        self.alpha = alpha
        self.baseline = baseline
        self.beta = beta
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> ConservativeLanes:
        baseline = lanes_of(get(self.baseline)(), settings, rngs)
        return ConservativeLanes(
            settings[0],
            len(settings),
            baseline,
            float(self.alpha),
            float(self.beta),
            float(self.lambda_),
            self.intercept,
        )

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        # the request's event names the decision, however late its reward comes
        self.lane.update_lanes(
            np.array([request.subtask]),
            np.asarray(request.z, dtype=float)[None],
            np.asarray(request.contexts, dtype=float)[None],
            np.array([decision.actor]),
            np.array([float(reward)]),
            events=request.event,
        )

    @property
    def learner_share(self) -> float:
        """The share of this run's decisions that played the learner's choice."""
        return float(self.lane.learner_plays[0] / max(self.lane.decisions, 1))


class ConservativeLanes:
    """R lanes of :class:`ConservativeLinUCB`.

    ``v`` ``(R, S, n, D)`` is the functional of the unknown rewards (module docstring),
    ``known`` ``(R,)`` is ``alpha`` times the observed rewards of the baseline's plays.
    ``pending`` maps a decision's event to the baseline plays it made whose reward is
    still to come: an event-driven world tells rewards late, in any order.
    """

    def __init__(
        self,
        setting: Setting,
        R: int,
        baseline: object,
        alpha: float,
        beta: float,
        lam: float,
        intercept: bool,
    ):
        S, n = setting.n_subtasks, setting.n_actors
        D = len(setting.shared_features) + len(setting.actor_features) + bool(intercept)
        self.model = RidgeLanes(R, S, n, D, lam)
        self.baseline = baseline
        self.alpha, self.beta, self.intercept = alpha, beta, intercept
        self.rr = np.arange(R)
        self.v = np.zeros((R, S, n, D))
        self.known = np.zeros(R)
        self.pending: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = {}
        self.last_event: int | None = None
        self.learner_plays = np.zeros(R, dtype=np.int64)
        self.decisions = 0
        self.last_scores = np.zeros((R, n))
        self.last_safety = np.zeros(R)

    def pessimistic(self, v: np.ndarray) -> np.ndarray:
        """``min over C of theta . v`` for each lane's functional ``v`` ``(R, S, n, D)``."""
        R = len(v)
        mean = (self.model.theta * v).reshape(R, -1).sum(axis=1)
        Av = (self.model.Ainv * v[..., None, :]).sum(axis=-1)
        quad = (Av * v).reshape(R, -1).sum(axis=1)
        return mean - self.beta * np.sqrt(np.maximum(quad, 0.0))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        rr, j = self.rr, subtasks
        X = block_features(z, contexts, self.intercept)
        mean, var = self.model.mean_and_variance(j, X)
        self.last_scores = mean + self.beta * np.sqrt(var, out=var)
        learner = masked_argmax(self.last_scores, available)
        base, _ = self.baseline.select_lanes(subtasks, z, contexts, event, hours, available)
        base = np.asarray(base, dtype=np.int64)
        xa, xb = X[rr, learner], X[rr, base]
        v = self.v.copy()
        v[rr, j, learner] += xa
        v[rr, j, base] -= (1.0 - self.alpha) * xb
        self.last_safety = self.pessimistic(v) + self.known
        play = (learner != base) & (self.last_safety >= 0.0)
        # the learner's requests join S now; the baseline's wait in P for their rewards
        self.v = np.where(play[:, None, None, None], v, self.v)
        waiting = ~play
        self.v[rr[waiting], j[waiting], base[waiting]] += self.alpha * xb[waiting]
        self.pending[int(event)] = (waiting, j.copy(), base, xb)
        self.last_event = int(event)
        self.learner_plays += play
        self.decisions += 1
        return np.where(play, learner, base), np.ones(len(rr))

    def update_lanes(self, subtasks, z, contexts, actors, rewards, events=None):
        rr = self.rr
        x = block_features(
            z, np.asarray(contexts, dtype=float)[rr, actors][:, None], self.intercept
        )
        rewards = np.asarray(rewards, dtype=float)
        self.model.update(subtasks, actors, x[:, 0], rewards)
        key = self.last_event if events is None else int(events)
        held = self.pending.pop(key, None) if key is not None else None
        if held is None:
            return  # a warm-start row: it trains the model only
        waiting, j, base, xb = held
        self.v[rr[waiting], j[waiting], base[waiting]] -= self.alpha * xb[waiting]
        self.known += np.where(waiting, self.alpha * rewards, 0.0)
