"""Baselines of the study: random choice and fixed lookup tables."""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from policies.base import BaseSelector, Decision, Request, Setting
from policies.registry import register


@register("random")
class RandomSelector(BaseSelector):
    """Uniform choice among the available actors."""

    def select(self, request: Request) -> Decision:
        available = np.flatnonzero(request.available)
        pick = int(available[self.rng.integers(len(available))])
        return Decision(pick, 1.0 / len(available))


class StaticTable(BaseSelector):
    """One fixed actor per subtask type; falls back to the next best if unavailable."""

    table_key: ClassVar[str]

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        self.preference = self._preference(setting)

    def _preference(self, setting: Setting) -> np.ndarray:
        """Actors ranked per subtask type, best first; shape (n_subtasks, n_actors)."""
        raise NotImplementedError

    def select(self, request: Request) -> Decision:
        ranked = self.preference[request.subtask]
        if request.available[ranked[0]]:
            return Decision(int(ranked[0]))
        for actor in ranked:
            if request.available[actor]:
                return Decision(int(actor))
        raise ValueError("no actor is available")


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
