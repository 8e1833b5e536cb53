"""Baselines of the study: random choice and fixed lookup tables."""

from __future__ import annotations

import numpy as np

from policies.base import BaseSelector, Request, Setting
from policies.lanes import OneLane
from policies.registry import register

#: random draws are taken from each lane's generator in blocks of this many
RANDOM_BLOCK = 256


@register("random")
class RandomSelector(OneLane, BaseSelector):
    """Uniform choice among the available actors.

    When every actor is available the draws come from the policy's generator in
    blocks of ``RANDOM_BLOCK`` (one numpy call per block instead of per request);
    otherwise one draw over the available actors.
    """

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> RandomLanes:
        return RandomLanes(settings[0].n_actors, rngs)


class RandomLanes:
    def __init__(self, n_actors: int, rngs: list[np.random.Generator]):
        self.n_actors = n_actors
        self.rngs = rngs
        R = len(rngs)
        self.block = np.empty((R, RANDOM_BLOCK), dtype=np.int64)
        # per lane: a lane whose actors are all available draws from its block, as a
        # scalar selector does (OneLane passes no mask then), whatever the other lanes do
        self.used = np.full(R, RANDOM_BLOCK, dtype=np.int64)
        self.rr = np.arange(R)
        self.uniform = np.full(R, 1.0 / n_actors)

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        if available is None:
            if self.used.max() == RANDOM_BLOCK:  # one reduction on the common path
                self._refill(self.rr)
            actors = self.block[self.rr, self.used]
            self.used += 1
            return actors, self.uniform.copy()
        actors = np.empty(len(self.rngs), dtype=np.int64)
        probabilities = np.empty(len(self.rngs))
        full = available.all(axis=1)
        lanes = np.flatnonzero(full)
        if lanes.size:
            self._refill(lanes)
            actors[lanes] = self.block[lanes, self.used[lanes]]
            self.used[lanes] += 1
            probabilities[lanes] = 1.0 / self.n_actors
        for r in np.flatnonzero(~full):
            choices = np.flatnonzero(available[r])
            actors[r] = choices[self.rngs[r].integers(len(choices))]
            probabilities[r] = 1.0 / len(choices)
        return actors, probabilities

    def _refill(self, lanes: np.ndarray) -> None:
        for r in lanes[self.used[lanes] == RANDOM_BLOCK].tolist():
            self.block[r] = self.rngs[r].integers(self.n_actors, size=RANDOM_BLOCK)
            self.used[r] = 0

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        pass


class StaticTable(OneLane, BaseSelector):
    """One fixed actor per subtask type; falls back to the next best if unavailable."""

    def _preference(self, setting: Setting) -> np.ndarray:
        """Actors ranked per subtask type, best first; shape (n_subtasks, n_actors)."""
        raise NotImplementedError

    def lanes(self, settings: list[Setting], rngs: list[np.random.Generator]) -> StaticLanes:
        return StaticLanes(np.stack([self._preference(s) for s in settings]))

    def scores(self, request: Request) -> np.ndarray:
        """The table's preference for the request's subtask type: n - 1 for the first choice,
        0 for the last (the best available score is the actor chosen)."""
        ranked = self.lane.preference[0, request.subtask]
        out = np.empty(len(ranked))
        out[ranked] = np.arange(len(ranked) - 1, -1, -1, dtype=float)
        return out


class StaticLanes:
    def __init__(self, preference: np.ndarray):
        self.preference = preference  # (R, n_subtasks, n_actors)
        self.rr = np.arange(len(preference))
        self.ones = np.ones(len(preference))

    def select_lanes(self, subtasks, z, contexts, event, hours, available=None):
        ranked = self.preference[self.rr, subtasks]  # (R, n_actors)
        if available is None:
            return ranked[:, 0], self.ones
        ok = np.take_along_axis(available, ranked, axis=1)
        if not ok.any(axis=1).all():
            raise ValueError("no actor is available")
        return ranked[self.rr, ok.argmax(axis=1)], self.ones

    def update_lanes(self, subtasks, z, contexts, actors, rewards):
        pass


@register("uninformed_static")
class UninformedStatic(StaticTable):
    """For each subtask type, the actor with the highest success/failure ratio, fixed."""

    requires = frozenset({"success_failure_ratio"})

    def _preference(self, setting: Setting) -> np.ndarray:
        ratio = np.asarray(setting.knowledge["success_failure_ratio"], dtype=float)
        # stable sort on the negated ratio: ties go to the lower actor index
        return np.argsort(-ratio.T, axis=1, kind="stable")


@register("informed_static")
class InformedStatic(StaticTable):
    """For each subtask type, the actor that an omniscient pass found best most often.

    The table comes from the simulator's first (omniscient) pass with the same seeds
    (model-spec section 6); this policy is a benchmark, not realisable in a mission.
    """

    requires = frozenset({"informed_table"})

    def _preference(self, setting: Setting) -> np.ndarray:
        counts = np.asarray(setting.knowledge["informed_table"], dtype=float)
        # counts[j, a]: how often actor a was the oracle's best for subtask j
        return np.argsort(-counts, axis=1, kind="stable")
