"""Warm start: prime a learning policy from logged ledger rows before a run.

A learning policy accepts ``prior`` (a path to a ledger CSV, a list of such paths,
or ``None``): that is configuration, checked and recorded with the scenario. The
policy never opens the file: the simulator reads it and hands the rows over
(``hand_prior``) as ``LoggedRows``, before ``bind``. ``bind`` then replays every row,
in file order, through the policy's own ``update`` before the first request of the
run, so a primed policy is in exactly the state it would have reached had it
observed those rows online. (Reading stays on the simulator's side so that the
column names live in one place, ``ledger.contract``, which policies may not import.)

The ledger columns used (docs/ledger.md) are ``subtask`` and ``actor`` (names,
mapped to indices through the ``Setting``), ``observed_reward`` (the reward the
logging policy was told), ``z_<name>`` for every ``Setting.shared_features`` and
``x_<name>`` for every ``Setting.actor_features`` (the chosen actor's context
row). ``probability``, ``event`` and ``hours`` are passed on when present.

A ledger row holds only the chosen actor's context, so the replayed ``Request``
has that row filled and every other row of ``contexts`` set to zero, and its
``available`` mask marks only the chosen actor. Consequently ``update``
implementations of learning policies must read only ``request.contexts[actor]``
(and ``request.z``), never the other rows; the policies in this package do so.
Every row is replayed, whatever its ``run`` or ``policy``: filter the ledger
beforehand to learn from a subset.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from policies.base import BaseSelector, Decision, Request, Setting

PriorSpec = str | os.PathLike[str] | Sequence[str | os.PathLike[str]] | None


@dataclass(frozen=True)
class LoggedRows:
    """The rows of one logged ledger, as the simulator read them, in file order.

    ``subtask`` and ``actor`` are names; ``shared`` holds one row per logged row of
    the shared context in ``Setting.shared_features`` order, ``chosen_context`` the
    chosen actor's context in ``Setting.actor_features`` order; ``probability``,
    ``event`` and ``hours`` are 1.0, 0 and 0.0 where the ledger had none.
    ``source`` and ``first_line`` (the file line of the first row) let a problem
    name the row it is about.
    """

    subtask: Sequence[str]
    actor: Sequence[str]
    observed_reward: Sequence[float]
    shared: np.ndarray
    chosen_context: np.ndarray
    probability: Sequence[float]
    event: Sequence[int]
    hours: Sequence[float]
    source: str = "prior"
    first_line: int = 2

    def __len__(self) -> int:
        return len(self.subtask)


def ledger_requests(
    prior: LoggedRows | Sequence[LoggedRows] | None, setting: Setting
) -> Iterator[tuple[Request, Decision, float]]:
    """Logged rows as ``(request, decision, reward)`` triples, in order.

    Args:
        prior: one ``LoggedRows``, a sequence of them (replayed in order) or ``None``.
        setting: the setting the policy is bound to; names in the rows are mapped
            to indices through it.

    Raises:
        ValueError: a row names a subtask or actor that is not in ``setting`` (the
            message names the source, the line and the value).
    """
    if prior is None:
        return
    subtask_index = {name: j for j, name in enumerate(setting.subtask_names)}
    actor_index = {name: a for a, name in enumerate(setting.actor_names)}
    n, d = setting.n_actors, len(setting.actor_features)
    for rows in [prior] if isinstance(prior, LoggedRows) else prior:
        for i in range(len(rows)):
            line = rows.first_line + i
            subtask = subtask_index.get(rows.subtask[i])
            if subtask is None:
                raise ValueError(
                    f"{rows.source}: row at line {line}: subtask {rows.subtask[i]!r} is not in "
                    f"this setting (known: {', '.join(setting.subtask_names)})"
                )
            actor = actor_index.get(rows.actor[i])
            if actor is None:
                raise ValueError(
                    f"{rows.source}: row at line {line}: actor {rows.actor[i]!r} is not in "
                    f"this setting (known: {', '.join(setting.actor_names)})"
                )
            contexts = np.zeros((n, d))
            contexts[actor] = rows.chosen_context[i]
            available = np.zeros(n, dtype=bool)
            available[actor] = True
            request = Request(
                subtask,
                np.array(rows.shared[i], dtype=float),
                contexts,
                available,
                event=rows.event[i],
                hours=rows.hours[i],
            )
            yield request, Decision(actor, rows.probability[i]), rows.observed_reward[i]


class LearningSelector(BaseSelector):
    """Base class of the learning policies: adds the ``prior`` warm start.

    Subclasses store ``prior`` in ``__init__`` and create their state in ``bind``.
    The warm start then happens by itself: every subclass's ``bind`` is wrapped
    (``__init_subclass__``) so that, when the outermost ``bind`` returns, the logged
    rows are replayed through ``update`` exactly once. A ``bind`` that still calls
    ``self._warm_start()`` itself (as older subclasses were told to) is harmless:
    inside ``bind`` that call only asks for the replay at the end, so it never runs
    before the subclass's state exists and never runs twice.
    """

    prior: PriorSpec = None
    #: the rows of the ledger(s) ``prior`` names, handed in by the simulator
    logged: Sequence[LoggedRows] | None = None

    def __init_subclass__(cls, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        bind = cls.bind
        if getattr(bind, "_warm_starts", False):
            return  # inherited already wrapped (a subclass that does not override bind)
        cls.bind = _warm_starting(bind)

    def hand_prior(self, logged: Sequence[LoggedRows]) -> None:
        """Give the policy the rows of its ``prior`` ledger(s), before ``bind``."""
        self.logged = tuple(logged)

    def logged_rows(self) -> Sequence[LoggedRows] | None:
        """The rows to warm-start from; refuses a ``prior`` whose rows were never handed in."""
        if self.prior is not None and self.logged is None:
            raise ValueError(
                f"{type(self).__name__}: prior {self.prior!r} was given but its rows were "
                "not handed in (the simulator reads the ledger: ledger.prior.read_prior)"
            )
        return self.logged

    def _warm_start(self) -> None:
        """Replay the logged rows through ``self.update`` (deferred to the end of ``bind``)."""
        if self.__dict__.get("_bind_depth", 0):
            return  # the outermost bind replays when it returns, once the state exists
        for request, decision, reward in ledger_requests(self.logged_rows(), self.setting):
            self.update(request, decision, reward)


def _warm_starting(bind: Callable[..., None]) -> Callable[..., None]:
    """``bind`` followed, in the outermost call only, by the warm start."""

    @functools.wraps(bind)
    def wrapped(self: LearningSelector, setting: Setting, rng: np.random.Generator) -> None:
        depth = self.__dict__.get("_bind_depth", 0)
        self._bind_depth = depth + 1
        try:
            bind(self, setting, rng)
        finally:
            self._bind_depth = depth
        if depth == 0:
            self._warm_start()

    wrapped._warm_starts = True  # type: ignore[attr-defined]
    return wrapped


def with_intercept(contexts: np.ndarray, intercept: bool) -> np.ndarray:
    """The per-arm feature matrix, with a trailing column of ones if ``intercept``."""
    contexts = np.asarray(contexts, dtype=float)
    if not intercept:
        return contexts
    ones = np.ones(contexts.shape[:-1] + (1,))
    return np.concatenate([contexts, ones], axis=-1)
