"""The hidden reward model (model-spec section 5): population, reward, oracle.

The population (success/failure counts, weight vectors, costs) is drawn once per
study from ``rewards.population_seed``, independent of the Monte Carlo seeds, and
held constant across runs and policies.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mission.config import Scenario

#: length of ``[z, x_v]``: 2 shared + 4 actor features
N_REWARD_FEATURES = 6


@dataclass(frozen=True, slots=True)
class Population:
    """Ground truth of one study.

    Attributes:
        successes, failures: ``(n_actors, n_subtasks)`` Beta counts ``s`` and ``f``.
        weights: ``(n_actors, n_subtasks, 6)`` weight vectors ``w_vj`` over ``[z, x_v]``.
        costs: ``(n_subtasks,)`` fixed cost ``c_j`` of each subtask type.
    """

    successes: np.ndarray
    failures: np.ndarray
    weights: np.ndarray
    costs: np.ndarray

    @property
    def success_failure_ratio(self) -> np.ndarray:
        return self.successes / self.failures


def draw_population(scenario: Scenario) -> Population:
    """Draw the population from ``rewards.population_seed``.

    Counts are integers drawn uniformly from the inclusive ranges; costs are
    continuous uniform. Actors are drawn in scenario order.
    """
    r = scenario.rewards
    rng = np.random.default_rng(r.population_seed)
    n_actors, n_types = len(scenario.actors), len(scenario.subtasks)
    is_crew = np.array([a.kind == "crew" for a in scenario.actors])[:, None]
    lo = np.where(is_crew, r.crew_successes[0], r.ground_successes[0])
    hi = np.where(is_crew, r.crew_successes[1], r.ground_successes[1])
    successes = rng.integers(lo, hi + 1, size=(n_actors, n_types))
    failures = rng.integers(r.failures[0], r.failures[1] + 1, size=(n_actors, n_types))
    weights = rng.beta(
        successes[..., None], failures[..., None], size=(n_actors, n_types, N_REWARD_FEATURES)
    )
    costs = rng.uniform(r.cost[0], r.cost[1], size=n_types)
    return Population(successes.astype(float), failures.astype(float), weights, costs)


def base_benefit(features: Sequence[np.ndarray], weights: Sequence[np.ndarray]) -> np.ndarray:
    """``[z, x_v] . w``: one term per feature of ``[z, x_v]``, summed in a fixed order.

    ``features[f]`` and ``weights[f]`` are feature f's values and weights, of any
    shapes that broadcast together (a shared feature's ``(n, 1)`` against the actors'
    ``(n, A)`` weights). The explicit left-to-right sum (rather than einsum or dot)
    makes the result independent of array shape, so the fast and live engines agree
    bit for bit.
    """
    total = features[0] * weights[0]
    for f in range(1, len(features)):
        total = total + features[f] * weights[f]
    return total


def assistance_cost(
    type_cost: np.ndarray | float,
    asleep: np.ndarray,
    on_eva: np.ndarray,
    asleep_penalty: float,
    eva_penalty: float,
) -> np.ndarray:
    """``c_j + penalty if asleep/off duty + penalty if on EVA``."""
    return type_cost + asleep_penalty * asleep + eva_penalty * on_eva


def oracle(rewards: np.ndarray) -> tuple[int, float]:
    """The best actor (first on ties) and its reward."""
    best = int(np.argmax(rewards))
    return best, float(rewards[best])
