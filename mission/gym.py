"""A Gymnasium environment of the assistance choice (``pip install 'mission-sim[gym]'``).

    import gymnasium as gym
    import mission.gym  # registers the environment

    env = gym.make("mission-sim/Assist-v0", scenario="scenarios/mars_sol.yaml")
    observation, info = env.reset(seed=0)  # run 0 of the scenario's study
    observation, reward, terminated, truncated, info = env.step(info["available"].argmax())

One episode is one run of the scenario (``mission.asktell.open_run``: study mode or task
mode), one step one request. ``reset(seed=s)`` plays run ``s``: the same world as run ``s`` of a study of
the scenario (``reset()`` without a seed plays the next run, from 0). The observation is a
dict: ``subtask`` (the failed subtask's type), ``z`` (the shared context) and
``contexts`` (one row per actor, the features of ``context.actor``, with the run's
proficiency where it is one of them). The action is an actor's index. The reward is
what a policy is told in that step: the request's own observed reward (with the
scenario's noise) in study mode and with ``assistance.feedback: immediate``; with
``on_completion`` (task mode's default) the rewards of the helps that ended since the
previous step, summed, and ``info["told"]`` names them (``{event: reward}``). ``info``
also has the answered request's ``event``, the chosen actor's expected ``reward``,
``oracle_actor``, ``oracle_reward``, ``regret``, the ``run``, and ``available``, the mask
of actors that can be asked at the next request (busy or unreachable ones are not; an
action outside it raises ``ValueError``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
except ImportError as exc:  # pragma: no cover - exercised only without the extra
    raise ImportError(
        "mission.gym needs gymnasium: pip install 'mission-sim[gym]' (or pip install gymnasium)"
    ) from exc

from mission.asktell import open_run
from mission.config import Scenario, load_scenario
from mission.engine.model import RequestModel
from policies.base import Request

ENV_ID = "mission-sim/Assist-v0"


class AssistEnv(gymnasium.Env):
    """Whom a failed robot asks for help, one request per step (module docstring)."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: str | Path | Scenario):
        self.scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
        if self.scenario.sweep is not None:
            raise ValueError(
                f"{self.scenario.name}: a sweep has many scenarios; {ENV_ID} takes one"
            )
        self.model = RequestModel(self.scenario)
        setting = self.model.setting({})
        A, k, d = setting.n_actors, len(setting.shared_features), len(setting.actor_features)
        self.actor_names = setting.actor_names
        self.observation_space = spaces.Dict(
            {
                "subtask": spaces.Discrete(setting.n_subtasks),
                "z": spaces.Box(-np.inf, np.inf, shape=(k,), dtype=np.float64),
                "contexts": spaces.Box(-np.inf, np.inf, shape=(A, d), dtype=np.float64),
            }
        )
        self.action_space = spaces.Discrete(A)
        self._next_run = 0
        self._run = None
        self._last: dict[str, Any] | None = None

    @staticmethod
    def _observation(request: Request) -> dict[str, Any]:
        return {
            "subtask": int(request.subtask),
            "z": np.asarray(request.z, dtype=np.float64),
            "contexts": np.asarray(request.contexts, dtype=np.float64),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        run = self._next_run if seed is None else int(seed)
        self._next_run = run + 1
        if self._run is not None:
            self._run.close()
        self._run = open_run(self.scenario, run, self.model)
        if self._run.done:
            raise ValueError(f"{self.scenario.name}: run {run} raises no request")
        request = self._run.ask()
        self._last = self._observation(request)
        return self._last, {"run": run, "event": 0, "available": request.available}

    def step(self, action: int) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        if self._run is None or self._run.done:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        outcome = self._run.tell(int(action))
        terminated = self._run.done
        available = np.zeros(len(self.actor_names), dtype=bool)
        if not terminated:
            request = self._run.ask()
            self._last = self._observation(request)
            available = request.available
        info = {
            "told": dict(outcome.told),
            "run": self._run.run,
            "event": outcome.event,
            "reward": outcome.reward,
            "oracle_actor": outcome.oracle_actor,
            "oracle_reward": outcome.oracle_reward,
            "regret": outcome.regret,
            "available": available,
        }
        reward = float(sum(r for _, r in outcome.told))
        return self._last, reward, terminated, False, info

    def close(self) -> None:
        if self._run is not None:
            self._run.close()
        super().close()


if ENV_ID not in gymnasium.registry:
    gymnasium.register(ENV_ID, entry_point="mission.gym:AssistEnv")
