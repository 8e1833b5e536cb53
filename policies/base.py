"""The selector protocol: how a policy is asked whom a failed robot should call.

A *selector* resolves one assistance request at a time. The simulator (or any
other driver: a test, a replay of a logged ledger) calls

1. ``bind(setting, rng)`` once, before the first request of a run. It fixes the
   problem's shape (actors, subtask types, feature names) and hands the selector
   its own random stream. Calling ``bind`` again resets all learnt state.
2. ``select(request) -> Decision`` for each request, and then
3. ``update(request, decision, reward)`` with the reward of the chosen actor only
   (bandit feedback: the rewards of the other actors are never revealed).

Optionally, ``scores(request)`` says why the last ``select`` chose: one number per
actor (higher is better: a UCB index, a sampled score, a predicted reward), or
``None`` for a policy that has no scores. :func:`scores_of` asks any selector,
including one that does not define the method.

A selector never imports the simulator: everything it may know arrives in the
``Setting`` and the ``Request``. Parameters go in the constructor (scikit-learn
style) and must be plain values, so that a scenario YAML can name them; learnt
state lives in attributes created by ``bind``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True, slots=True)
class Setting:
    """What a selector knows about the problem before the first request.

    Attributes:
        actor_names: the actors, in the order of the rows of ``Request.contexts``.
        actor_kinds: ``"crew"`` or ``"ground"`` for each actor.
        subtask_names: the subtask types, indexed by ``Request.subtask``.
        shared_features: names of the entries of ``Request.z``.
        actor_features: names of the columns of ``Request.contexts``.
        knowledge: privileged tables that some baselines are defined by, keyed by
            name. The simulator fills in what a selector class lists in its
            ``requires`` attribute: ``"success_failure_ratio"`` (array actors x
            subtasks of the population's s/f counts, the "uninformed" prior the
            study gives its static policy) and ``"informed_table"`` (array of one
            actor index per subtask, from an omniscient pass). Learning policies
            should leave it alone.
    """

    actor_names: tuple[str, ...]
    actor_kinds: tuple[str, ...]
    subtask_names: tuple[str, ...]
    shared_features: tuple[str, ...]
    actor_features: tuple[str, ...]
    knowledge: dict[str, Any] = field(default_factory=dict)

    @property
    def n_actors(self) -> int:
        return len(self.actor_names)

    @property
    def n_subtasks(self) -> int:
        return len(self.subtask_names)


@dataclass(frozen=True, slots=True)
class Request:
    """One assistance request, as the selector sees it.

    Attributes:
        subtask: index of the failed subtask's type in ``Setting.subtask_names``.
        z: shared (environment) context, shape ``(k,)``.
        contexts: one row of actor context per actor, shape ``(n_actors, d)``.
            Rows follow ``Setting.actor_names``. Treat as read-only.
        available: boolean mask, shape ``(n_actors,)``: who may be chosen now.
            The selector must choose an available actor.
        event: index of this request within the run (0, 1, 2, ...).
        hours: mission time of the request in hours.
    """

    subtask: int
    z: np.ndarray
    contexts: np.ndarray
    available: np.ndarray
    event: int = 0
    hours: float = 0.0


@dataclass(frozen=True, slots=True)
class Decision:
    """The selector's answer: the chosen actor and the probability of that choice.

    ``probability`` is the probability with which the selector's own randomness
    would have picked this actor for this request (1.0 for a deterministic
    choice). It is logged so that a ledger supports off-policy evaluation.
    """

    actor: int
    probability: float = 1.0


class PolicyError(RuntimeError):
    """A selector broke the protocol (an unknown or unavailable actor, a bad probability).

    The engines raise it with the policy's label, the run and the event in the message.
    ``lane``, ``what`` and ``why`` are set when a lane driver raises it without knowing
    those, for the engine to complete (see :func:`policies.lanes.lane_fault`).
    """

    def __init__(
        self, message: str, lane: int | None = None, what: str = "", why: str = ""
    ) -> None:
        super().__init__(message)
        self.lane, self.what, self.why = lane, what, why


def decision_fault(decision: object, available: np.ndarray) -> tuple[str, str] | None:
    """What is wrong with a selector's answer, as ``(what it returned, why that is wrong)``.

    None for a valid answer: a :class:`Decision` whose actor is an int index of an
    available actor and whose probability is a finite number in (0, 1]. A few
    isinstance checks: cheap enough for every decision of the scalar engines.
    """
    if not isinstance(decision, Decision):
        return (
            f"{decision!r} ({type(decision).__name__})",
            "not a Decision: select must return Decision(actor, probability)",
        )
    actor, p = decision.actor, decision.probability
    if isinstance(actor, bool) or not isinstance(actor, int | np.integer):
        return f"actor {actor!r} ({type(actor).__name__})", "expected an actor index (an int)"
    n = len(available)
    if not 0 <= actor < n:
        return f"actor {actor}", f"which is not an actor (expected 0..{n - 1})"
    if not available[actor]:
        free = ", ".join(str(a) for a in np.flatnonzero(available))
        return f"actor {actor}", f"which is not available (available: {free})"
    number = isinstance(p, float | int | np.floating | np.integer) and not isinstance(p, bool)
    if not (number and 0.0 < p <= 1.0):  # NaN and inf fail the comparison too
        return (
            f"probability {p!r} for actor {actor}",
            "expected a number with 0 < probability <= 1 (the chance of this choice)",
        )
    return None


@runtime_checkable
class Selector(Protocol):
    """The interface every policy implements (see the module docstring)."""

    #: privileged tables this selector needs in ``Setting.knowledge``.
    requires: ClassVar[frozenset[str]]

    def bind(self, setting: Setting, rng: np.random.Generator) -> None: ...

    def select(self, request: Request) -> Decision: ...

    def update(self, request: Request, decision: Decision, reward: float) -> None: ...


def scores_of(selector: object, request: Request) -> np.ndarray | None:
    """The per-actor scores behind ``selector``'s last ``select`` (of ``request``), or None.

    None when the selector defines no ``scores`` method or has no scores (random).
    The array is a copy, shape ``(n_actors,)``.
    """
    method = getattr(selector, "scores", None)
    if method is None:
        return None
    scores = method(request)
    return None if scores is None else np.array(scores, dtype=float)


class BaseSelector:
    """Convenience base class: stores the setting and the random stream.

    Subclasses override ``bind`` (calling ``super().bind``) to create their state,
    ``select``, and, if they learn, ``update``.
    """

    requires: ClassVar[frozenset[str]] = frozenset()

    setting: Setting
    rng: np.random.Generator

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        self.setting = setting
        self.rng = rng

    def select(self, request: Request) -> Decision:  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        """Non-learning selectors ignore feedback."""

    def scores(self, request: Request) -> np.ndarray | None:
        """Each actor's score behind the last ``select`` of ``request``; None without scores.

        Call it right after ``select(request)``: a policy that samples (Thompson)
        cannot recompute its scores without drawing again, so the built-ins return
        the scores of their last decision. Override it to expose yours.
        """
        return None

    def get_params(self) -> dict[str, Any]:
        """The constructor parameters, as a scenario would write them."""
        from policies.registry import constructor_parameters

        return {name: getattr(self, name) for name in constructor_parameters(type(self))}

    def __repr__(self) -> str:
        params = ", ".join(f"{k}={v!r}" for k, v in self.get_params().items())
        return f"{type(self).__name__}({params})"


def choose_among(scores: np.ndarray, available: np.ndarray) -> int:
    """Index of the highest score among available actors; ties go to the lowest index.

    The tie rule is deterministic so that a ledger depends only on the seeds.
    """
    if available.all():
        return int(np.argmax(scores))
    masked = np.where(available, scores, -np.inf)
    return int(np.argmax(masked))
