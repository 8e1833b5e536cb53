"""The one decision step: oracle, policy, reward, noise and proficiency, for R lanes.

A *lane* is one run's copy of one policy (``policies.lanes``). ``DecisionKernel``
holds the lanes' proficiency tables and records; ``decide`` resolves one request in
every lane at once. The lockstep engine calls it with a block of runs (request e of
every run, then e + 1); an event-driven world calls it with one lane through
``OnlineDecisions``, with the free actors as the availability mask. Every number of
a ledger row is computed here, element-wise across lanes, so a run's rows do not
depend on the engine, the block or the block size.
"""

from __future__ import annotations

import numpy as np

from mission.engine.model import EventArrays, RequestModel, concat_arrays
from policies.base import PolicyError
from policies.lanes import LaneSelector, ScalarLanes, lane_fault

#: what ``decide`` records per request and lane (the rest is gathered from the tape),
#: as rows of two arrays
_INTS = ("subtask", "actor", "oracle_actor")
_FLOATS = ("probability", "proficiency", "reward", "observed_reward", "oracle_reward")


class DecisionKernel:
    """One policy's decisions in R lanes (``lanes=None``: the oracle's own choices).

    ``runs[lane]`` and ``label`` name the run and the policy in a ``PolicyError``.
    ``capacity`` is the expected number of requests (the buffers grow past it).
    """

    def __init__(
        self,
        model: RequestModel,
        n_lanes: int,
        lanes: LaneSelector | None,
        label: str = "",
        runs: list[int] | None = None,
        capacity: int = 64,
    ):
        h = model.scenario.humans
        A, J = model.n_actors, model.n_subtasks
        self.lanes = lanes
        # ScalarLanes checks each lane's Decision as it collects them (decision_fault);
        # a native lane implementation answers in arrays, checked here in one pass
        self._check_arrays = lanes is not None and not isinstance(lanes, ScalarLanes)
        self.label = label
        self.runs = list(range(n_lanes)) if runs is None else runs
        self.n_actors = A
        self.column = model.proficiency_column
        self.step, self.cap = h.proficiency_step, h.proficiency_cap
        # stored (lane, subtask, actor), so that a lane's row for its request is one
        # contiguous slice found by one flat index (``proficiency`` is the (R, A, J) view)
        self._proficiency = np.full((n_lanes, J, A), h.proficiency_start)
        self.n_subtasks = J
        self.n_decisions = 0
        #: what the last ``decide(learn=False)`` held back from the policy
        self.last_feedback: tuple | None = None
        self._lane_index = np.arange(n_lanes)
        self._lane_task = np.arange(n_lanes) * J  # + subtask: flat (lane, subtask)
        self._lane_actor = np.arange(n_lanes) * A  # + actor: flat (lane, actor)
        self._ones = np.ones(n_lanes)
        # event-major (E, R): one row is written per request
        capacity = max(capacity, 1)
        self._ints = np.empty((len(_INTS), capacity, n_lanes), dtype=np.int64)
        self._floats = np.empty((len(_FLOATS), capacity, n_lanes))
        self._name_rows()

    def _name_rows(self) -> None:
        self._rows = dict(zip(_INTS, self._ints, strict=True))
        self._rows.update(zip(_FLOATS, self._floats, strict=True))

    def _reserve(self, k: int) -> int:
        """The first of ``k`` free record rows (the buffers doubled as often as needed)."""
        n = self.n_decisions
        while n + k > self._ints.shape[1]:
            self._ints = np.concatenate([self._ints, np.empty_like(self._ints)], axis=1)
            self._floats = np.concatenate([self._floats, np.empty_like(self._floats)], axis=1)
            self._name_rows()
        return n

    @property
    def proficiency(self) -> np.ndarray:
        """Proficiency ``(R, actors, subtasks)`` before the next request (a view)."""
        return self._proficiency.transpose(0, 2, 1)

    @property
    def best_counts(self) -> np.ndarray:
        """How often each actor was the oracle's best, per lane and subtask type ``(R, J, A)``.

        Counted from the records when asked, rather than by a scatter-add per request.
        """
        R, J, A, n = len(self._lane_index), self.n_subtasks, self.n_actors, self.n_decisions
        rows = self._rows
        cell = (self._lane_task + rows["subtask"][:n]) * A + rows["oracle_actor"][:n]
        return np.bincount(cell.reshape(-1), minlength=R * J * A).reshape(R, J, A)

    def _broken(self, event: int, lane: int, what: str, why: str) -> PolicyError:
        return PolicyError(
            f"policy {self.label!r} returned {what} at event {event} "
            f"of run {self.runs[lane]}, {why}"
        )

    def check_subtasks(self, subtasks: np.ndarray) -> None:
        """Refuse requests of subtask types outside the table (``IndexError``), before
        ``decide`` reads a wrong row for them: callers check a block's at once."""
        subtasks = np.asarray(subtasks)
        if subtasks.size and not 0 <= subtasks.min() <= subtasks.max() < self.n_subtasks:
            raise IndexError(
                f"subtasks {subtasks!r}: each must be one of the {self.n_subtasks} subtask types"
            )

    def decide(
        self,
        subtasks: np.ndarray,
        base: np.ndarray,
        cost: np.ndarray,
        context: np.ndarray | None,
        z: np.ndarray | None,
        event: int,
        hours: float,
        noise: np.ndarray | None = None,
        available: np.ndarray | None = None,
        learn: bool = True,
    ) -> np.ndarray:
        """Resolve one request in every lane; returns the chosen actors ``(R,)``.

        ``learn=False``: the policy is not told the reward now; ``last_feedback`` holds
        what it would have been told, for ``tell`` when the assistance ends (task mode's
        ``assistance.feedback: on_completion``). Proficiency grows now either way: the
        help is given now.

        ``subtasks`` ``(R,)``, each a known type (:meth:`check_subtasks`); ``base``,
        ``cost``, ``noise`` and ``available`` ``(R, A)`` (None: no noise, every actor
        available); ``context`` ``(R, A, d)`` with the proficiency column still zero;
        ``z`` ``(R, k)`` (both unused, and may be None, for the oracle's pass).
        """
        A = self.n_actors
        n = self._reserve(1)
        # each record is written where it is computed (out=): one numpy call, not two
        rows = self._rows
        lane_task = self._lane_task + subtasks
        prof = self._proficiency.reshape(-1, A).take(lane_task, axis=0)  # (R, A)
        rewards = base * prof
        rewards /= cost
        best = rows["oracle_actor"][n]
        if available is None:
            rewards.argmax(axis=1, out=best)
        else:
            np.where(available, rewards, -np.inf).argmax(axis=1, out=best)
        lanes = self.lanes
        if lanes is None:
            actors, probabilities = best, self._ones
        else:
            if self.column is not None:
                context = context.copy()
                context[:, :, self.column] = prof
            try:
                actors, probabilities = lanes.select_lanes(
                    subtasks, z, context, event, hours, available
                )
            except PolicyError as exc:
                if exc.lane is None:
                    raise
                raise self._broken(event, exc.lane, exc.what, exc.why) from None
            if self._check_arrays:
                fault = lane_fault(actors, probabilities, available, self.n_actors, len(subtasks))
                if fault is not None:
                    raise self._broken(event, *fault)
        at_actor = self._lane_actor + actors  # flat (lane, actor) of (R, A) arrays
        reward = rewards.take(at_actor, out=rows["reward"][n])
        if noise is None:
            observed = rows["observed_reward"][n]
            observed[:] = reward
        else:
            observed = np.add(reward, noise.take(at_actor), out=rows["observed_reward"][n])
        if lanes is not None:
            if learn:
                lanes.update_lanes(subtasks, z, context, actors, observed)
            else:  # copies: the record buffers are reused by the next request
                self.last_feedback = (
                    (
                        subtasks.copy(),
                        None if z is None else z.copy(),
                        None if context is None else context.copy(),
                        actors.copy(),
                        observed.copy(),
                    ),
                    # an ordinary selector's update gets the request it answered
                    lanes.held() if hasattr(lanes, "held") else None,
                )
        chosen_prof = prof.take(at_actor, out=rows["proficiency"][n])
        rows["subtask"][n] = subtasks
        rows["actor"][n] = actors
        rows["probability"][n] = probabilities
        rewards.take(self._lane_actor + best, out=rows["oracle_reward"][n])
        self.n_decisions = n + 1
        grown = chosen_prof + self.step
        self._proficiency.reshape(-1)[lane_task * A + actors] = (
            grown if self.cap is None else np.minimum(grown, self.cap)
        )
        return actors

    def last_records(self) -> dict[str, np.ndarray]:
        """The last decision's records, one entry per lane for each record (``actor``,
        ``reward``, ``observed_reward``, ``oracle_actor``, ``oracle_reward``, ...), copies."""
        n = self.n_decisions - 1
        if n < 0:
            raise IndexError("no decision yet")
        return {k: v[n].copy() for k, v in self._rows.items()}

    def tell(self, feedback: tuple) -> None:
        """Hand the policy a reward ``decide(learn=False)`` held back (``last_feedback``)."""
        if self.lanes is not None:
            arguments, requests = feedback
            if requests is not None:
                self.lanes.restore(requests)
            self.lanes.update_lanes(*arguments)

    def records(self, tape: EventArrays) -> dict[str, np.ndarray]:
        """Each lane's ledger records ``(R, n)`` (``context`` ``(R, n, d)``).

        ``tape`` holds the requests decided, ``(R, n, A, ...)``. What the choice does
        not feed back into (cost, benefit, context of the chosen actor) is gathered
        here, once, rather than per request.
        """
        n = self.n_decisions
        R = len(self._lane_index)
        rows = {k: np.ascontiguousarray(v[:n].T) for k, v in self._rows.items() if k != "subtask"}
        actor, proficiency = rows["actor"], rows.pop("proficiency")

        def chosen(values: np.ndarray) -> np.ndarray:  # (R, n, A, ...) -> (R, n, ...)
            index = actor.reshape(R, n, 1, *([1] * (values.ndim - 3)))
            return np.take_along_axis(values, index, axis=2)[:, :, 0]

        context = chosen(tape.context)
        if self.column is not None:
            context[:, :, self.column] = proficiency
        return {
            "event": np.broadcast_to(np.arange(n, dtype=np.int64), (R, n)),
            "actor": actor,
            "probability": rows["probability"],
            "benefit": chosen(tape.base) * proficiency,
            "cost": chosen(tape.cost),
            "reward": rows["reward"],
            "observed_reward": rows["observed_reward"],
            "oracle_actor": rows["oracle_actor"],
            "oracle_reward": rows["oracle_reward"],
            "context": context,
        }


class OnlineDecisions:
    """One policy deciding one request at a time, as an event-driven world raises them.

    The kernel with one lane: ``selector`` is an ordinary bound selector (``None``
    with ``omniscient=True``: the oracle's choices, the first pass of
    ``informed_static``). Keeps the requests it answered, for the ledger.
    """

    def __init__(
        self,
        model: RequestModel,
        selector: object | None,
        omniscient: bool = False,
        label: str = "",
        run: int = 0,
    ):
        self.model = model
        self.selector = selector
        lanes = None if omniscient else ScalarLanes.bound([selector], model.n_actors)
        self.kernel = DecisionKernel(model, 1, lanes, label, [run])
        self._requests: list[EventArrays] = []

    @property
    def proficiency(self) -> np.ndarray:
        """Proficiency ``(actors, subtasks)``, before the next request."""
        return self.kernel.proficiency[0]

    @property
    def best_counts(self) -> np.ndarray:
        """How often each actor was the oracle's best ``(subtasks, actors)``."""
        return self.kernel.best_counts[0]

    def assign(
        self,
        event: int,
        subtask: int,
        arrays: EventArrays,
        row: int,
        hours: float,
        available: np.ndarray | None = None,
        noise: np.ndarray | None = None,
        learn: bool = True,
    ) -> int:
        """Resolve request ``row`` of ``arrays``; returns the chosen actor.

        ``available`` ``(A,)`` masks the busy actors; ``noise`` ``(A,)`` is added to
        the chosen actor's reward to give the observed one. ``learn=False``: the reward
        is held back (``held``) until ``tell``, when the assistance ends.
        """
        one = slice(row, row + 1)
        if not 0 <= subtask < self.kernel.n_subtasks:
            self.kernel.check_subtasks(np.array([subtask]))
        actors = self.kernel.decide(
            np.array([subtask]),
            arrays.base[one],
            arrays.cost[one],
            arrays.context[one],
            arrays.policy_z[one],
            event,
            hours,
            None if noise is None else noise[None],
            None if available is None else available[None],
            learn,
        )
        if len(arrays.base) > 1:
            arrays = EventArrays(*(getattr(arrays, f)[one] for f in EventArrays.__slots__))
        self._requests.append(arrays)
        return int(actors[0])

    @property
    def held(self) -> tuple | None:
        """The reward the last ``assign(learn=False)`` held back from the policy."""
        return self.kernel.last_feedback

    def tell(self, feedback: tuple) -> None:
        """Hand the policy a held-back reward (the assistance it was for has ended)."""
        self.kernel.tell(feedback)

    def tape(self) -> EventArrays:
        """The requests answered, in order of decision."""
        return concat_arrays(self._requests) if self._requests else self.model.no_requests()

    def columns(self) -> dict[str, np.ndarray]:
        """The records ``(n,)`` of each decision (``context`` ``(n, d)``)."""
        tape = self.tape()
        stacked = EventArrays(*(getattr(tape, f)[None] for f in EventArrays.__slots__))
        return {k: v[0] for k, v in self.kernel.records(stacked).items()}

    @property
    def records(self) -> dict[str, list]:
        """The records as lists, one entry per decision."""
        return {k: list(v) if k == "context" else v.tolist() for k, v in self.columns().items()}
