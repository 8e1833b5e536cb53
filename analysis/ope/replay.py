"""The replay method for learning targets (Li, Chu, Langford and Wang, WSDM 2011).

A learning target (LinUCB, LinTS, softmax over a learnt model) changes with what it
sees, so no fixed reweighting of the log describes it. Replay feeds it the logged
events of a run in order; where it picks the logged actor the event is *accepted*:
the target is told the logged reward and learns from it, and the reward counts
towards its value. Other events are skipped, as if they never happened.

Under uniform logging every accepted event is an unbiased draw of what the target
would have met (Li et al., Theorem 1). For non-uniform logging the known correction
is rejection sampling: a matched event is accepted with probability
``p_min / mu_i`` (``mu_i`` its logged propensity, ``p_min`` a lower bound of every
propensity the logger ever had; here the smallest it logged), which makes every
action equally likely to be accepted, as under uniform logging with probability
``p_min``. The price: about ``p_min`` of the events are kept, and the target learns
from far fewer events than it would have met online, so the estimate is its value
over a shorter history (see docs/ope.md).

The target is duck-typed (this package never imports the policies): anything with
``choose(event) -> actor`` and ``learn(event, reward)``, one per run, made by the
caller from its own knowledge of each event's contexts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from analysis.ope.estimators import BOOTSTRAP, Estimate, bootstrap_interval


class ReplayTarget(Protocol):
    """One run's copy of a learning target, as replay drives it."""

    def choose(self, event: int) -> int: ...

    def learn(self, event: int, reward: float) -> None: ...


class FixedChoices:
    """A fixed target's choices for one run, drawn beforehand from its probabilities.

    A fixed target's choice at an event does not depend on what it learnt, so its
    replay needs only a draw from its distribution there: ``choices`` ``(E,)``.
    """

    def __init__(self, choices: np.ndarray):
        self.choices = choices

    def choose(self, event: int) -> int:
        return int(self.choices[event])

    def learn(self, event: int, reward: float) -> None:
        pass


def draw_choices(probabilities: np.ndarray, seed: int) -> np.ndarray:
    """One actor per event ``(R, E)`` from a fixed target's probabilities ``(R, E, A)``."""
    u = np.random.default_rng(seed).random(probabilities.shape[:-1])
    cdf = np.cumsum(probabilities, axis=-1)
    chosen = (cdf <= (u * cdf[..., -1])[..., None]).sum(axis=-1)
    return np.minimum(chosen, probabilities.shape[-1] - 1)


@dataclass(frozen=True)
class ReplayResult:
    """Which events each run accepted, and the estimates they give."""

    accepted: np.ndarray  # (R, E) bool
    p_min: float
    estimates: dict[str, Estimate]


def replay(
    make_target: Callable[[int], ReplayTarget],
    action: np.ndarray,
    pscore: np.ndarray,
    reward: np.ndarray,
    outcomes: dict[str, np.ndarray] | None = None,
    rejection: bool = True,
    seed: int = 0,
    resamples: int = BOOTSTRAP,
) -> ReplayResult:
    """Replay ``R`` logged runs ``(R, E)`` through fresh targets ``make_target(r)``.

    ``reward`` is what an accepted event teaches the target; ``outcomes`` (default
    ``{"reward": reward}``) are averaged over the accepted events, each with a 95%
    interval (bootstrap over runs). ``rejection=False`` keeps every match (the
    uniform-logging method, biased otherwise).
    """
    R, E = action.shape
    p_min = float(pscore.min())
    accept_draw = np.random.default_rng(seed).random((R, E))
    keep_chance = p_min / pscore if rejection else np.ones_like(pscore)
    accepted = np.zeros((R, E), dtype=bool)
    for r in range(R):
        target = make_target(r)
        logged, chance, draws, taught = action[r], keep_chance[r], accept_draw[r], reward[r]
        for e in range(E):
            if target.choose(e) == logged[e] and draws[e] < chance[e]:
                accepted[r, e] = True
                target.learn(e, float(taught[e]))
    outcomes = outcomes if outcomes is not None else {"reward": reward}
    rng = np.random.default_rng(seed + 1)
    estimates = {}
    count = accepted.sum(axis=1).astype(float)
    for name, y in outcomes.items():
        num = np.where(accepted, y, 0.0).sum(axis=1)
        total = count.sum()
        value = float(num.sum() / total) if total > 0 else float("nan")
        lo, hi = bootstrap_interval(num, count, rng, resamples)
        estimates[name] = Estimate("replay", value, lo, hi, float(total), int(y.size))
    return ReplayResult(accepted, p_min, estimates)
