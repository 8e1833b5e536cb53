"""Step 5's policy: ask whoever is awake and cheapest-looking, learnt by running means.

Used with: mission-sim --import examples/authoring/my_policy.py examples/authoring/05_own_policy.yaml
"""

import numpy as np

import policies
from policies import Decision
from policies.registry import Bound
from policies.warmstart import LearningSelector


@policies.register("awake_mean")
class AwakeMean(LearningSelector):
    """Best running mean reward per subtask type, with optimism for untried actors.

    Parameters:
        optimism: the mean assumed for an actor not yet tried, default 10.0.
    """

    parameter_bounds = {"optimism": Bound(0.0, 1e6)}

    def __init__(self, optimism: float = 10.0, prior=None):
        self.optimism = optimism
        self.prior = prior

    def bind(self, setting, rng):
        super().bind(setting, rng)
        self.total = np.zeros((setting.n_subtasks, setting.n_actors))
        self.count = np.zeros((setting.n_subtasks, setting.n_actors))

    def select(self, request):
        j = request.subtask
        self.last = np.where(
            self.count[j] > 0, self.total[j] / np.maximum(self.count[j], 1), self.optimism
        )
        return Decision(policies.choose_among(self.last, request.available), 1.0)

    def update(self, request, decision, reward):
        self.total[request.subtask, decision.actor] += reward
        self.count[request.subtask, decision.actor] += 1

    def scores(self, request):
        return self.last
