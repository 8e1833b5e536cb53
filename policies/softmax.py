"""Boltzmann (softmax) selectors with exact propensities, for logging and as OPE targets.

``softmax`` learns: its scores are a per-actor ridge regression's predictions, as
``epsilon_greedy``'s. ``softmax_table`` does not: its scores are a fixed table per
subtask type (the omniscient pass's table, or the population's s/f ratio), so its
action probabilities depend on the subtask alone; it is the "fixed target" of
off-policy evaluation (``mission-sim evaluate``, docs/ope.md).

Both choose actor ``a`` among the available ones with probability

    P(a) = exp((s_a - max s) / temperature) / sum_b exp((s_b - max s) / temperature)

by one uniform draw per request from the policy's own stream (inverse CDF, actors
in index order), and log that ``P(a)`` exactly: it is the chance the draw had of
landing on ``a``. ``action_probabilities`` gives every actor's P for a request, so
an evaluator can reweight by the whole distribution, not only the chosen actor's.
"""

from __future__ import annotations

import numpy as np

from policies.base import BaseSelector, Setting
from policies.lanes import OneLane
from policies.linucb import RidgeLanes
from policies.registry import register
from policies.warmstart import LearningSelector, PriorSpec, with_intercept

#: what ``softmax_table`` may score actors by
TABLES = ("informed", "sf_ratio")


def boltzmann(scores: np.ndarray, temperature: float, available: np.ndarray | None) -> np.ndarray:
    """Each lane's Boltzmann probabilities ``(R, n)`` over its available actors.

    Shifted by the lane's best available score, so no exponent overflows; an
    unavailable actor gets exactly 0.
    """
    scores = np.asarray(scores, dtype=float)
    if available is not None:
        scores = np.where(available, scores, -np.inf)
    top = scores.max(axis=1, keepdims=True)
    weights = np.exp((scores - top) / temperature)
    return weights / weights.sum(axis=1, keepdims=True)


def draw(probabilities: np.ndarray, rngs: list[np.random.Generator]) -> np.ndarray:
    """One actor per lane by inverse CDF on one uniform of the lane's own stream."""
    R, n = probabilities.shape
    u = np.array([rng.random() for rng in rngs])
    cdf = np.cumsum(probabilities, axis=1)
    # u * total lands on [0, total): an actor of probability 0 is never drawn
    actors = (cdf <= (u * cdf[:, -1])[:, None]).sum(axis=1)
    # rounding can leave the last cumsum a hair below total: never past the last actor
    # with mass, never on a zero-mass one
    actors = np.minimum(actors, n - 1)
    zero = probabilities[np.arange(R), actors] == 0
    if zero.any():
        last = n - 1 - np.argmax(probabilities[:, ::-1] > 0, axis=1)
        actors = np.where(zero, last, actors)
    return actors


class _SoftmaxLanes:
    """Shared lane code: ``scores`` per lane from the subclass, then draw and log."""

    def __init__(self, rngs: list[np.random.Generator], temperature: float, n: int):
        self.rngs, self.temperature = rngs, temperature
        self.rr = np.arange(len(rngs))
        self.last_scores = np.zeros((len(rngs), n))

    def lane_scores(self, subtasks, z, contexts) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def probabilities_lanes(self, subtasks, z, contexts, available=None) -> np.ndarray:
        """Every actor's probability ``(R, n)`` of being chosen for this request."""
        self.last_scores = self.lane_scores(subtasks, z, contexts)
        return boltzmann(self.last_scores, self.temperature, available)

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        p = self.probabilities_lanes(subtasks, z, contexts, available)
        actors = draw(p, self.rngs)
        return actors, p[self.rr, actors]

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        pass


def _check_temperature(temperature: float) -> None:
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature}")


@register("softmax")
class Softmax(OneLane, LearningSelector):
    """Boltzmann exploration over per-actor ridge predictions, with exact propensities.

    Per subtask type and actor a, a ridge regression ``theta_a = (lambda_ I + sum x
    x^T)^-1 sum r x`` on ``x = request.contexts[a]`` (plus a constant 1 if
    ``intercept``) scores ``s_a = x . theta_a``; actor a is drawn with probability
    ``exp(s_a / temperature) / sum_b exp(s_b / temperature)`` over the available
    actors, and ``Decision.probability`` is that number. Runs in lanes.

    Parameters:
        temperature: > 0, in reward units; smaller is greedier, default 0.2.
        lambda_: ridge regularisation, default 1.0.
        intercept: append a constant 1 to the actor features, default False.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    def __init__(
        self,
        temperature: float = 0.2,
        lambda_: float = 1.0,
        intercept: bool = False,
        prior: PriorSpec = None,
    ):
        self.temperature = temperature
        self.lambda_ = lambda_
        self.intercept = intercept
        self.prior = prior

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> RidgeSoftmaxLanes:
        _check_temperature(self.temperature)
        return RidgeSoftmaxLanes(
            settings[0], rngs, float(self.temperature), float(self.lambda_), self.intercept
        )


class RidgeSoftmaxLanes(_SoftmaxLanes):
    def __init__(self, setting: Setting, rngs, temperature: float, lam: float, intercept: bool):
        super().__init__(rngs, temperature, setting.n_actors)
        d = len(setting.actor_features) + bool(intercept)
        self.model = RidgeLanes(len(rngs), setting.n_subtasks, setting.n_actors, d, lam)
        self.intercept = intercept

    def lane_scores(self, subtasks, z, contexts) -> np.ndarray:
        return self.model.mean(subtasks, with_intercept(contexts, self.intercept))

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        x = with_intercept(contexts[self.model.rr, actors], self.intercept)
        self.model.update(subtasks, actors, x, rewards)


@register("softmax_table")
class SoftmaxTable(OneLane, BaseSelector):
    """Boltzmann choice over a fixed score table per subtask type; it does not learn.

    ``table: informed`` scores 1 the actor the omniscient pass found best most often
    for the subtask type (``informed_static``'s choice) and 0 the others;
    ``table: sf_ratio`` scores each actor by the population's success/failure ratio
    (``uninformed_static``'s ranking). Actor a is drawn with probability
    ``exp(s_a / temperature) / sum_b exp(s_b / temperature)`` over the available
    actors, logged exactly. Its probabilities depend on the subtask type alone.

    Parameters:
        table: ``informed`` or ``sf_ratio``, default ``informed``.
        temperature: > 0, default 0.5.
    """

    requires = frozenset({"informed_table", "success_failure_ratio"})

    def __init__(self, table: str = "informed", temperature: float = 0.5):
        if table not in TABLES:
            raise ValueError(f"table must be one of {', '.join(TABLES)}, got {table!r}")
        self.table = table
        self.temperature = temperature

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> TableSoftmaxLanes:
        _check_temperature(self.temperature)
        return TableSoftmaxLanes(np.stack([self._scores(s) for s in settings]), rngs, self)

    def _scores(self, setting: Setting) -> np.ndarray:
        """The table ``(n_subtasks, n_actors)`` of one run."""
        if self.table == "informed":
            counts = np.asarray(setting.knowledge["informed_table"], dtype=float)
            best = np.argmax(counts, axis=1)  # ties: lowest index, as informed_static
            out = np.zeros_like(counts)
            out[np.arange(len(best)), best] = 1.0
            return out
        return np.asarray(setting.knowledge["success_failure_ratio"], dtype=float).T


class TableSoftmaxLanes(_SoftmaxLanes):
    def __init__(self, table: np.ndarray, rngs, selector: SoftmaxTable):
        super().__init__(rngs, float(selector.temperature), table.shape[2])
        self.table = table  # (R, n_subtasks, n_actors)

    def lane_scores(self, subtasks, z, contexts) -> np.ndarray:
        return self.table[self.rr, subtasks]
