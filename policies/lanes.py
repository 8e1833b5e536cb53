"""Lanes: one policy resolving the same request of several independent runs at once.

In study mode every Monte Carlo run has the same number of requests at the same
ticks, so a block of R runs can be stepped in lockstep: request e of run 0, of
run 1, ... of run R-1, then request e + 1. A *lane* is one run's copy of a policy.
A policy whose arithmetic is written for a leading lane axis does the work of R
decisions in one numpy step, which is where the engine's speed comes from.

Contract: lane r must behave exactly as a scalar selector bound with
``settings[r]`` and ``rngs[r]``, to the last bit, whatever R is. Native lane
implementations therefore use only element-wise operations and reductions along
one axis (never a BLAS product whose rounding could depend on the batch shape),
and their scalar selectors run the same code with one lane. Tests check both.

Every selector works in lanes: ``lanes_of`` uses a class's native implementation
when it has one (a ``lanes`` method) and otherwise ``ScalarLanes``, which loops
over R ordinary selectors.
"""

from __future__ import annotations

import copy
from typing import Protocol

import numpy as np

from policies.base import Decision, PolicyError, Request, Setting, decision_fault


class LaneSelector(Protocol):
    """R independent copies of a policy, stepped together."""

    def select_lanes(
        self,
        subtasks: np.ndarray,
        z: np.ndarray,
        contexts: np.ndarray,
        event: int,
        hours: float,
        available: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """Chosen actor ``(R,)`` and its probability ``(R,)`` for each lane.

        ``subtasks`` is ``(R,)``, ``z`` is ``(R, k)``, ``contexts`` is ``(R, n_actors, d)``,
        ``available`` is ``(R, n_actors)`` or None when every actor is available.
        """
        ...

    def update_lanes(
        self,
        subtasks: np.ndarray,
        z: np.ndarray,
        contexts: np.ndarray,
        actors: np.ndarray,
        rewards: np.ndarray,
    ) -> None:
        """Feed back each lane's reward of its chosen actor (``contexts`` as in select)."""
        ...


class ArgmaxLanes:
    """``select_lanes`` of lanes that take the best ``scores`` among the available actors
    (a deterministic choice: probability 1); the scores stay in ``last_scores``."""

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        scores = self.scores(subtasks, z, contexts)
        self.last_scores = scores
        if available is not None:
            scores = np.where(available, scores, -np.inf)
        return scores.argmax(axis=1), np.ones(len(scores))


class ScalarLanes:
    """Lanes made of R ordinary selectors (any third-party policy works this way)."""

    def __init__(self, template, settings: list[Setting], rngs: list[np.random.Generator]):
        self.selectors = []
        for setting, rng in zip(settings, rngs, strict=True):
            selector = copy.deepcopy(template)
            selector.bind(setting, rng)
            self.selectors.append(selector)
        self.n_actors = settings[0].n_actors
        self._all = np.ones(self.n_actors, dtype=bool)
        self._requests: list[Request] = []
        self._decisions: list[Decision] = []

    @classmethod
    def bound(cls, selectors: list, n_actors: int) -> ScalarLanes:
        """Lanes of the very selectors given, bound by their owner (no copies).

        An event-driven engine asks one selector one request at a time; through
        this it consumes that selector's answers the way it consumes any lane's.
        """
        lanes = cls.__new__(cls)
        lanes.selectors = list(selectors)
        lanes.n_actors = n_actors
        lanes._all = np.ones(n_actors, dtype=bool)
        lanes._requests, lanes._decisions = [], []
        return lanes

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        actors = np.empty(len(self.selectors), dtype=np.int64)
        probabilities = np.empty(len(self.selectors))
        self._requests, self._decisions = [], []
        for r, selector in enumerate(self.selectors):
            mask = self._all if available is None else available[r]
            request = Request(int(subtasks[r]), z[r], contexts[r], mask, event, hours)
            decision = selector.select(request)
            fault = decision_fault(decision, mask)
            if fault is not None:
                raise PolicyError(f"lane {r}: returned {fault[0]}, {fault[1]}", r, *fault)
            actors[r], probabilities[r] = decision.actor, decision.probability
            self._requests.append(request)
            self._decisions.append(decision)
        return actors, probabilities

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        for selector, request, decision, reward in zip(
            self.selectors, self._requests, self._decisions, rewards.tolist(), strict=True
        ):
            selector.update(request, decision, reward)

    def held(self) -> tuple[list[Request], list[Decision]]:
        """The last ``select_lanes``' requests and decisions, for a reward told later
        (``restore`` before ``update_lanes``): each ``update`` then gets its own request."""
        return self._requests, self._decisions

    def restore(self, held: tuple[list[Request], list[Decision]]) -> None:
        self._requests, self._decisions = held


def lane_fault(
    actors: np.ndarray,
    probabilities: np.ndarray,
    available: np.ndarray | None,
    n_actors: int,
    lanes: int | None = None,
) -> tuple[int, str, str] | None:
    """The first lane whose answer breaks the protocol, as ``(lane, what, why)``; or None.

    ``actors`` must be integers, each a known actor (available where ``available``
    is given) and ``probabilities`` finite numbers in (0, 1], one of each per lane
    (``lanes`` of them; None: as many as ``probabilities`` has). One vectorised pass
    over the lanes: a handful of numpy operations per request.
    """
    actors, probabilities = np.asarray(actors), np.asarray(probabilities)
    R = len(probabilities) if probabilities.ndim == 1 else -1
    if lanes is not None and lanes != R:
        R = -1
    if (
        actors.shape != (R,)
        or actors.dtype.kind not in "iu"
        or probabilities.dtype.kind not in "fiu"
    ):
        return (
            0,
            f"actors {actors!r} and probabilities {probabilities!r}",
            "expected an integer array of actors and an array of probabilities, one per lane",
        )
    # the common case in three reductions: viewed unsigned, a negative actor is huge; a
    # NaN probability fails both comparisons, inf the second. ufunc.reduce directly:
    # the array methods add a Python call each, a third of a small reduction's cost
    unsigned = actors.view(actors.dtype.str.replace("i", "u"))
    if (
        np.maximum.reduce(unsigned) < n_actors
        and np.minimum.reduce(probabilities) > 0.0
        and np.maximum.reduce(probabilities) <= 1.0
        and (available is None or available[np.arange(R), actors].all())
    ):
        return None
    ok = (actors >= 0) & (actors < n_actors) & (probabilities > 0.0) & (probabilities <= 1.0)
    if available is not None:
        ok &= available[np.arange(R), np.clip(actors, 0, n_actors - 1)]
    r = int(np.flatnonzero(~ok)[0])
    mask = np.ones(n_actors, dtype=bool) if available is None else available[r]
    decision = Decision(int(actors[r]), float(probabilities[r]))
    what, why = decision_fault(decision, mask) or ("", "")
    return r, what, why


def lanes_of(selector, settings: list[Setting], rngs: list[np.random.Generator]) -> LaneSelector:
    """R lanes of ``selector`` (an unbound instance carrying its parameters)."""
    native = getattr(selector, "lanes", None)
    if native is None:
        return ScalarLanes(selector, settings, rngs)  # each copy warm-starts in bind
    lanes = native(settings, rngs)
    logged_rows = getattr(selector, "logged_rows", None)
    prior = logged_rows() if logged_rows is not None else None
    if prior is not None:
        from policies.warmstart import ledger_requests

        R = len(settings)
        for request, decision, reward in ledger_requests(prior, settings[0]):
            lanes.update_lanes(
                np.full(R, request.subtask),
                np.broadcast_to(np.asarray(request.z, dtype=float), (R, len(request.z))),
                np.broadcast_to(request.contexts, (R, *request.contexts.shape)),
                np.full(R, decision.actor),
                np.full(R, float(reward)),
            )
    return lanes


class OneLane:
    """Mixin for selectors with a native lane implementation: the scalar API on one lane.

    Subclasses implement ``lanes(settings, rngs)``. ``bind`` makes one lane (after
    the next class's ``bind``, and then replays a warm-start ledger if the selector
    has one), and ``select``/``update`` run the lane code with R = 1, so the scalar
    and the lane results are the same numbers.
    """

    lane: object

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        self.lane = self.lanes([setting], [rng])
        warm_start = getattr(self, "_warm_start", None)
        if warm_start is not None:
            warm_start()

    @property
    def last_scores(self) -> np.ndarray:
        """Every actor's score at the last ``select``, where the policy has scores."""
        return self.lane.last_scores[0]

    def scores(self, request: Request) -> np.ndarray | None:
        """The last ``select``'s per-actor scores (see ``BaseSelector.scores``)."""
        last = getattr(self.lane, "last_scores", None)
        return None if last is None else np.array(last[0], dtype=float)

    def select(self, request: Request) -> Decision:
        available = np.asarray(request.available, dtype=bool)
        actors, probabilities = self.lane.select_lanes(
            np.array([request.subtask]),
            np.asarray(request.z, dtype=float)[None],
            np.asarray(request.contexts, dtype=float)[None],
            request.event,
            request.hours,
            None if available.all() else available[None],
        )
        return Decision(int(actors[0]), float(probabilities[0]))

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        self.lane.update_lanes(
            np.array([request.subtask]),
            np.asarray(request.z, dtype=float)[None],
            np.asarray(request.contexts, dtype=float)[None],
            np.array([decision.actor]),
            np.array([float(reward)]),
        )
