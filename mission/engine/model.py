"""The request model: what the world says about each request before a policy chooses.

``RequestModel.event_arrays`` turns the humans' states at a batch of requests into the
reward model's and the policy's arrays; every engine builds its requests here, so a
new cost term or context feature is written once.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ledger.prior import hand_prior
from mission.actors import ASLEEP_CODES, EVA, History, read_histories
from mission.clock import environment
from mission.config import REWARD_ACTOR_FEATURES, Scenario
from mission.rewards import (
    N_REWARD_FEATURES,
    Population,
    assistance_cost,
    base_benefit,
    draw_population,
)
from mission.world import NOISE, policy_stream, stream
from policies import registry
from policies.base import Setting

_LOC_FEATURES = {
    "loc_sleeping": 0,
    "loc_habitat": 1,
    "loc_eva": 2,
    "loc_on_duty": 3,
    "loc_off_duty": 4,
}


@dataclass(frozen=True, slots=True)
class EventArrays:
    """Everything exogenous about a batch of ``n`` requests (leading axis ``n``).

    ``base`` is the benefit before proficiency, ``[z, x_v] . w_vj``; ``cost`` includes
    the asleep/EVA penalties; ``context`` is the policy's actor context with the
    proficiency column (if any) left at zero, to be filled per policy.
    """

    z: np.ndarray  # (n, 2) reward-model shared context
    policy_z: np.ndarray  # (n, k) the policy's shared context
    codes: np.ndarray  # (n, A) location codes
    state: np.ndarray  # (n, A, 4) reward-model actor features
    base: np.ndarray  # (n, A)
    cost: np.ndarray  # (n, A)
    asleep: np.ndarray  # (n, A) bool
    context: np.ndarray  # (n, A, d)


def concat_arrays(parts: list[EventArrays]) -> EventArrays:
    """Batches of requests joined along their request axis."""
    return EventArrays(
        *(np.concatenate([getattr(p, f) for p in parts]) for f in EventArrays.__slots__)
    )


class RequestModel:
    """The scenario's fixed parts for one study: population, feature layout, setting."""

    def __init__(self, scenario: Scenario, population: Population | None = None):
        self.scenario = scenario
        self.population = population or draw_population(scenario)
        self.is_crew = np.array([a.kind == "crew" for a in scenario.actors])
        self.shared_index = [("season", "light").index(f) for f in scenario.context.shared]
        self.actor_features = tuple(scenario.context.actor)
        self.proficiency_column = (
            self.actor_features.index("proficiency")
            if "proficiency" in self.actor_features
            else None
        )
        self.n_actors = len(scenario.actors)
        self.n_subtasks = len(scenario.subtasks)
        # (subtasks, actors) per reward feature: a request's weights are one row of each
        self._weights_by_feature = [
            np.ascontiguousarray(self.population.weights[:, :, f].T)
            for f in range(N_REWARD_FEATURES)
        ]

    def setting(self, knowledge: dict) -> Setting:
        s = self.scenario
        return Setting(
            actor_names=s.actor_names,
            actor_kinds=tuple(a.kind for a in s.actors),
            subtask_names=s.subtask_names,
            shared_features=tuple(s.context.shared),
            actor_features=self.actor_features,
            knowledge=knowledge,
        )

    def event_arrays(
        self,
        ticks: np.ndarray,
        codes: np.ndarray,
        state: np.ndarray,
        types: np.ndarray,
        weights: np.ndarray | None = None,
    ) -> EventArrays:
        """Reward-model and context arrays for requests at ``ticks`` of ``types``.

        ``weights`` ``(n, A, 6)`` replaces the population's fixed weights per event
        (drifting humans, ``mission.drift``); None is the study's model.
        """
        s = self.scenario
        n, A = codes.shape
        z = environment(s.clock, ticks)
        features = [z[:, 0:1], z[:, 1:2], *(state[:, :, i] for i in range(state.shape[-1]))]
        if weights is None:
            by_feature = [table.take(types, axis=0) for table in self._weights_by_feature]
        else:
            by_feature = [weights[..., f] for f in range(N_REWARD_FEATURES)]
        base = base_benefit(features, by_feature)
        # np.isin costs tens of microseconds per call, most of a live request's set-up
        asleep = codes == ASLEEP_CODES[0]
        for code in ASLEEP_CODES[1:]:
            asleep |= codes == code
        cost = assistance_cost(
            self.population.costs[types][:, None],
            asleep,
            codes == EVA,
            s.rewards.asleep_penalty,
            s.rewards.eva_penalty,
        )
        context = np.zeros((n, A, len(self.actor_features)))
        for c, name in enumerate(self.actor_features):
            if name in REWARD_ACTOR_FEATURES:
                context[:, :, c] = state[:, :, REWARD_ACTOR_FEATURES.index(name)]
            elif name in _LOC_FEATURES:
                context[:, :, c] = codes == _LOC_FEATURES[name]
            elif name == "asleep":
                context[:, :, c] = asleep
            elif name == "is_crew":
                context[:, :, c] = self.is_crew[None, :]
        return EventArrays(z, z[:, self.shared_index], codes, state, base, cost, asleep, context)

    def no_requests(self) -> EventArrays:
        """The arrays of an empty batch, with every trailing axis in place."""
        A = self.n_actors
        return self.event_arrays(
            np.empty(0),
            np.empty((0, A), dtype=np.int64),
            np.empty((0, A, 4)),
            np.empty(0, dtype=np.int64),
        )


def build_tape(
    model: RequestModel, histories: list[History], ticks: np.ndarray, types: np.ndarray
) -> EventArrays:
    """The arrays of requests at ``ticks``, the humans read from their recorded histories."""
    codes, state = read_histories(histories, ticks)
    return model.event_arrays(ticks, codes, state, types)


#: requests of one run read from its histories at a time into the block's arrays: the
#: reading's temporaries (a few times the tape's own bytes) are a window's, not the run's
TAPE_WINDOW = 1 << 16


def block_tape(
    model: RequestModel,
    histories: list[list[History]],
    ticks: np.ndarray,
    types: np.ndarray,
    adjust: Callable[[int, EventArrays], EventArrays] | None = None,
) -> EventArrays:
    """The stacked arrays ``(R, n, ...)`` of a block of runs sharing ``ticks``.

    Each run's tape (``build_tape``, then ``adjust(r, tape)`` if given) is copied into
    the block's arrays as soon as it is made, so a block holds one copy of its tapes,
    not two; run by run, because one pass over the whole block is slower (its
    temporaries do not fit in the cache). A long run is read ``TAPE_WINDOW`` requests
    at a time (every number of a request is its own: the same bytes as one call);
    with ``adjust`` (drift, which reads the run's requests as a whole) in one piece.
    """
    out: dict[str, np.ndarray] = {}
    n = len(ticks)
    step = n if adjust is not None else TAPE_WINDOW
    for r, run in enumerate(histories):
        for start in range(0, max(n, 1), max(step, 1)):
            window = slice(start, start + step)
            tape = build_tape(model, run, ticks[window], types[r][window])
            if adjust is not None:
                tape = adjust(r, tape)
            for field in EventArrays.__slots__:
                value = getattr(tape, field)
                if field not in out:
                    out[field] = np.empty((len(histories), n, *value.shape[1:]), value.dtype)
                out[field][r, window] = value
            del tape
    return EventArrays(**out)


def make_selector(scenario: Scenario, model: RequestModel, p: int, seed: int, knowledge: dict):
    """Policy ``p`` of the scenario, bound to its setting and its run's stream."""
    spec = scenario.policies[p]
    selector = registry.make(spec.name, spec.params)
    setting = model.setting({k: knowledge[k] for k in getattr(selector, "requires", ())})
    hand_prior(selector, setting)
    selector.bind(setting, policy_stream(seed, spec.display))
    return selector


def knowledge(model: RequestModel, informed: np.ndarray | None) -> dict:
    """What a policy may be told about the world (each policy takes what it requires)."""
    return {
        "success_failure_ratio": model.population.success_failure_ratio,
        "informed_table": informed,
    }


def needs_informed(scenario: Scenario) -> bool:
    """Whether some policy needs the oracle's table, hence a first omniscient pass."""
    return any(
        "informed_table" in getattr(registry.get(p.name), "requires", ()) for p in scenario.policies
    )


def observation_noise(
    scenario: Scenario, seed: int, n_events: int, n_actors: int
) -> np.ndarray | None:
    """Study mode's noise on every actor's reward at every request, or None without noise."""
    sd = scenario.rewards.noise_sd
    if sd <= 0:
        return None
    return stream(seed, NOISE).normal(0.0, sd, size=(n_events, n_actors))
