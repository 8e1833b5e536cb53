"""The one decision step: oracle, policy, reward, noise and proficiency, for R lanes.

A *lane* is one run's copy of one policy (``policies.lanes``). ``DecisionKernel``
holds the lanes' proficiency tables and records; ``decide`` resolves one request in
every lane at once. The lockstep engine calls it with a block of runs (request e of
every run, then e + 1); an event-driven world calls it with one lane through
``OnlineDecisions``, with the free actors as the availability mask. Every number of
a ledger row is computed here, element-wise across lanes, so a run's rows do not
depend on the engine, the block or the block size.

Where Numba is installed, the work around the policy's calls is compiled
(:mod:`mission.engine.decide_kernel`: one call before the choice, one after, and
the oracle's pass over a whole block in one call); the numpy code here is the
fallback and the reference, with the same bits.
"""

from __future__ import annotations

import functools
from types import ModuleType
from typing import NamedTuple

import numpy as np

from mission.engine.model import EventArrays, RequestModel, concat_arrays
from policies import compiled
from policies.base import PolicyError
from policies.lanes import LaneSelector, ScalarLanes, lane_fault

#: what ``decide`` records per request and lane (the rest is gathered from the tape),
#: as rows of two arrays, in the order of :mod:`mission.engine.decide_kernel`'s indices
_INTS = ("subtask", "actor", "oracle_actor")
_FLOATS = ("probability", "proficiency", "reward", "observed_reward", "oracle_reward")
_OBSERVED = _FLOATS.index("observed_reward")
_ORACLE_ACTOR = _INTS.index("oracle_actor")
#: stand-ins for a mask or a noise the request has none of: one array type per
#: argument of the compiled kernels, whatever the request
_NO_MASK = np.ones((1, 1), dtype=np.bool_)
_NO_NOISE = np.zeros((1, 1))
_INT, _FLOAT = np.dtype(np.int64), np.dtype(np.float64)


class RequestColumns(NamedTuple):
    """A block's tapes as the compiled kernel reads them, request-major: ``types``
    ``(E, R)``, ``base``, ``cost``, ``noise`` ``(E, R, A)`` (``noise`` None: none).

    Request e of every lane is then one contiguous block; in the tapes' run-major
    layout ``(R, E, ...)`` it is spread over R pages, and reading it cost more than
    the kernel's arithmetic (a cache and TLB miss per lane and array).
    """

    types: np.ndarray
    base: np.ndarray
    cost: np.ndarray
    noise: np.ndarray | None

    @classmethod
    def of(cls, types: np.ndarray, tape: EventArrays, noise: np.ndarray | None) -> RequestColumns:
        """The columns of stacked tapes ``(R, E, ...)`` (copies)."""

        def major(values: np.ndarray) -> np.ndarray:
            return np.ascontiguousarray(values.swapaxes(0, 1))

        return cls(
            major(types),
            major(tape.base),
            major(tape.cost),
            None if noise is None else major(noise),
        )


@functools.cache
def compiled_kernels() -> ModuleType | None:
    """:mod:`mission.engine.decide_kernel`, or None where Numba is not installed or fails
    (:func:`policies.compiled.load`)."""
    return compiled.load("mission.engine.decide_kernel", "the engine decides")


class DecisionKernel:
    """One policy's decisions in R lanes (``lanes=None``: the oracle's own choices).

    ``runs[lane]`` and ``label`` name the run and the policy in a ``PolicyError``.
    ``capacity`` is the expected number of requests (the buffers grow past it).
    ``use_kernel=False`` runs the numpy code where the compiled kernel would (the same
    bits, tests/test_decide_kernel.py).
    """

    def __init__(
        self,
        model: RequestModel,
        n_lanes: int,
        lanes: LaneSelector | None,
        label: str = "",
        runs: list[int] | None = None,
        capacity: int = 64,
        use_kernel: bool = True,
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
        self.kernels = compiled_kernels() if use_kernel else None
        # stored (lane, subtask, actor), so that a lane's row for its request is one
        # contiguous slice found by one flat index (``proficiency`` is the (R, A, J) view)
        self._proficiency = np.full((n_lanes, J, A), h.proficiency_start)
        self.n_subtasks = J
        self.n_decisions = 0
        self._lane_index = np.arange(n_lanes)
        self._lane_task = np.arange(n_lanes) * J  # + subtask: flat (lane, subtask)
        self._lane_actor = np.arange(n_lanes) * A  # + actor: flat (lane, actor)
        self._ones = np.ones(n_lanes)
        # the compiled kernel's scratch: each request's proficiencies and rewards (R, A)
        self._prof, self._rewards = np.empty((n_lanes, A)), np.empty((n_lanes, A))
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

    def _unknown_subtask(self, subtasks: np.ndarray) -> IndexError:
        return IndexError(
            f"subtasks {subtasks!r}: each must be one of the {self.n_subtasks} subtask types"
        )

    def decide(
        self,
        subtasks: np.ndarray,
        base: np.ndarray,
        cost: np.ndarray,
        context: np.ndarray,
        z: np.ndarray,
        event: int,
        hours: float,
        noise: np.ndarray | None = None,
        available: np.ndarray | None = None,
    ) -> np.ndarray:
        """Resolve one request in every lane; returns the chosen actors ``(R,)``.

        ``subtasks`` ``(R,)``; ``base``, ``cost``, ``noise`` and ``available`` ``(R, A)``
        (None: no noise, every actor available); ``context`` ``(R, A, d)`` with the
        proficiency column still zero; ``z`` ``(R, k)``.
        """
        if self.kernels is None:
            return self._decide_numpy(
                subtasks, base, cost, context, z, event, hours, noise, available
            )
        return self._decide_compiled(
            subtasks, base, cost, context, z, event, hours, noise, available
        )

    def decide_oracle(self, columns: RequestColumns) -> None:
        """Every request of ``columns`` (a block's tapes) with the oracle's choices, in
        one compiled call where Numba is installed; for a kernel without lanes."""
        if self.lanes is not None:
            raise ValueError("decide_oracle is the pass of a kernel without lanes")
        types, base, cost, noise = columns
        if self.kernels is None:
            for e in range(len(types)):
                self._decide_numpy(
                    types[e], base[e], cost[e], None, None, e, 0.0,
                    None if noise is None else noise[e],
                )  # fmt: skip
            return
        n = self._reserve(len(types))
        cap = self.cap
        stopped = self.kernels.oracle_pass(
            self._proficiency, types, base, cost, _NO_NOISE[None] if noise is None else noise,
            noise is not None, self.step, 0.0 if cap is None else cap, cap is not None,
            self._prof, self._rewards, self._ones, self._ints, self._floats, n,
        )  # fmt: skip
        if stopped >= 0:
            self.n_decisions = n + stopped
            raise self._unknown_subtask(types[stopped])
        self.n_decisions = n + len(types)

    def _decide_compiled(
        self,
        subtasks: np.ndarray,
        base: np.ndarray,
        cost: np.ndarray,
        context: np.ndarray,
        z: np.ndarray,
        event: int,
        hours: float,
        noise: np.ndarray | None,
        available: np.ndarray | None,
    ) -> np.ndarray:
        # the numpy code's steps, with the work before the policy's choice and after it
        # one compiled call each (mission.engine.decide_kernel)
        kernels, lanes = self.kernels, self.lanes
        n = self._reserve(1)
        masked = available is not None
        mask = available if masked else _NO_MASK
        if kernels.prepare(
            self._proficiency, subtasks, base, cost, mask, masked, self._prof, self._rewards,
            self._ints, self._floats, n,
        ) >= 0:  # fmt: skip
            raise self._unknown_subtask(subtasks)
        if lanes is None:
            actors, probabilities, check = self._ints[_ORACLE_ACTOR, n], self._ones, False
        else:
            if self.column is not None:
                context = context.copy()
                context[:, :, self.column] = self._prof
            try:
                actors, probabilities = lanes.select_lanes(
                    subtasks, z, context, event, hours, available
                )
            except PolicyError as exc:
                if exc.lane is None:
                    raise
                raise self._broken(event, exc.lane, exc.what, exc.why) from None
            check = self._check_arrays
            shape = subtasks.shape
            if check and not (
                type(actors) is np.ndarray
                and actors.dtype is _INT
                and actors.shape == shape
                and type(probabilities) is np.ndarray
                and probabilities.dtype is _FLOAT
                and probabilities.shape == shape
            ):  # the kernel checks int64 and float64 arrays; lane_fault the others
                fault = lane_fault(actors, probabilities, available, self.n_actors)
                if fault is not None:
                    raise self._broken(event, *fault)
                actors = np.asarray(actors, dtype=np.int64)
                probabilities = np.asarray(probabilities, dtype=np.float64)
        cap = self.cap
        bad = kernels.record(
            actors, probabilities, check, mask, masked, subtasks,
            _NO_NOISE if noise is None else noise, noise is not None, self._prof,
            self._rewards, self._proficiency, self.step, 0.0 if cap is None else cap,
            cap is not None, self._ints, self._floats, n,
        )  # fmt: skip
        if bad >= 0:  # the kernel found a fault: lane_fault words it
            raise self._broken(event, *lane_fault(actors, probabilities, available, self.n_actors))
        if lanes is not None:
            lanes.update_lanes(subtasks, z, context, actors, self._floats[_OBSERVED, n])
        self.n_decisions = n + 1
        return actors

    def _decide_numpy(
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
    ) -> np.ndarray:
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
                fault = lane_fault(actors, probabilities, available, self.n_actors)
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
            lanes.update_lanes(subtasks, z, context, actors, observed)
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
    ) -> int:
        """Resolve request ``row`` of ``arrays``; returns the chosen actor.

        ``available`` ``(A,)`` masks the busy actors; ``noise`` ``(A,)`` is added to
        the chosen actor's reward to give the observed one.
        """
        one = slice(row, row + 1)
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
        )
        if len(arrays.base) > 1:
            arrays = EventArrays(*(getattr(arrays, f)[one] for f in EventArrays.__slots__))
        self._requests.append(arrays)
        return int(actors[0])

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
