"""A mission-sim policy in its own package: softmax (Boltzmann) exploration over
running mean rewards, one table per subtask type (the built-in
``softmax`` scores with a ridge model of the context instead).

Installed with ``pip install ./examples/policy_plugin``, it is found through the
entry point ``mean_softmax`` of the group ``mission_sim.policies`` (see pyproject.toml):
no ``--import`` and no ``@register`` needed.
"""

from __future__ import annotations

import numpy as np

from policies import Decision, Request, Setting
from policies.registry import Bound
from policies.warmstart import LearningSelector, PriorSpec


class MeanSoftmax(LearningSelector):
    """Softmax exploration over each actor's mean reward per subtask type (no context).

    Parameters:
        temperature: larger explores more; probabilities are exp(mean / temperature), default 0.5.
        prior: ledger CSV path (or list of paths) to warm-start from, default None.
    """

    #: checked by `mission-sim validate` and listed by `mission-sim policies`
    parameter_bounds = {"temperature": Bound(0.0, 100.0, lo_open=True)}

    def __init__(self, temperature: float = 0.5, prior: PriorSpec = None):
        # parameters only: plain values a scenario can write (scikit-learn style)
        self.temperature = temperature
        self.prior = prior

    def bind(self, setting: Setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)  # stores self.setting and self.rng
        shape = (setting.n_subtasks, setting.n_actors)
        self.total = np.zeros(shape)
        self.count = np.zeros(shape)
        self._last = np.zeros(setting.n_actors)
        # no self._warm_start() needed: LearningSelector replays `prior` after bind

    def select(self, request: Request) -> Decision:
        mean = self.total[request.subtask] / np.maximum(self.count[request.subtask], 1.0)
        logits = np.where(request.available, mean / self.temperature, -np.inf)
        p = np.exp(logits - logits.max())
        p /= p.sum()
        actor = int(self.rng.choice(len(p), p=p))  # draws only from self.rng
        self._last = mean
        # the exact probability of this choice: off-policy evaluation divides by it
        return Decision(actor, float(p[actor]))

    def update(self, request: Request, decision: Decision, reward: float) -> None:
        # only the chosen actor's reward is known; a warm start's replayed request
        # holds only the chosen actor's context row, so never read the other rows
        self.total[request.subtask, decision.actor] += reward
        self.count[request.subtask, decision.actor] += 1.0

    def scores(self, request: Request) -> np.ndarray:
        """The mean rewards the last choice was drawn from."""
        return self._last.copy()
