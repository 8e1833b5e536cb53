"""Drive mission-sim's Gymnasium environment with another library's bandit, and compare it
with mission-sim's own policy on the same worlds.

    pip install '.[gym]' mabwiser
    python examples/gym/mabwiser_linucb.py scenarios/mars_sol.yaml --runs 5

MABWiser's LinUCB (disjoint: one ridge model per arm) takes one context vector per
decision, the same for every arm; here it is the request's shared context followed by
every actor's row, and one MABWiser bandit per subtask type, as mission-sim keeps one
per type. MABWiser's ``predict_expectations`` of LinUCB are its upper confidence bounds
``x . beta + alpha sqrt(x^T A^-1 x)``; the best of them among the available actors is
taken (a bandit not fitted yet takes the next available arm in turn). mission-sim's
``linucb_hybrid`` runs on the same episodes (``reset(seed=run)``: the same worlds).
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np
from mabwiser.mab import MAB, LearningPolicy

import mission.gym
from policies import registry
from policies.base import Request


def flat(observation: dict) -> np.ndarray:
    return np.concatenate([observation["z"], observation["contexts"].ravel()])[None]


def mabwiser_episode(env, run: int, alpha: float) -> float:
    observation, info = env.reset(seed=run)
    arms = list(range(env.action_space.n))
    bandits: dict[int, MAB] = {}
    regret, terminated = 0.0, False
    while not terminated:
        j, x = observation["subtask"], flat(observation)
        bandit = bandits.get(j)
        if bandit is None:  # MABWiser must be fitted before it predicts
            scores = np.roll(np.arange(len(arms), 0, -1), len(bandits)).astype(float)
        else:
            expectations = bandit.predict_expectations(x)
            scores = np.array([expectations[a] for a in arms])
        action = int(np.argmax(np.where(info["available"], scores, -np.inf)))
        observation_next, reward, terminated, _, info = env.step(action)
        if bandit is None:
            bandits[j] = bandit = MAB(arms, LearningPolicy.LinUCB(alpha=alpha), seed=run)
            bandit.fit([action], [reward], x)
        else:
            bandit.partial_fit([action], [reward], x)
        regret += info["regret"]
        observation = observation_next
    return regret


def ours_episode(env, run: int, name: str) -> float:
    policy = registry.make(name)
    policy.bind(env.model.setting({}), np.random.default_rng(run))
    observation, info = env.reset(seed=run)
    regret, terminated = 0.0, False
    while not terminated:
        request = Request(
            observation["subtask"], observation["z"], observation["contexts"], info["available"]
        )
        decision = policy.select(request)
        observation, reward, terminated, _, info = env.step(decision.actor)
        policy.update(request, decision, reward)
        regret += info["regret"]
    return regret


def compare(scenario: str, runs: int, alpha: float = 1.0) -> dict[str, list[float]]:
    """Each run's final regret of MABWiser's LinUCB and of mission-sim's linucb_hybrid."""
    env = gymnasium.make(mission.gym.ENV_ID, scenario=scenario).unwrapped
    return {
        "MABWiser LinUCB": [mabwiser_episode(env, r, alpha) for r in range(runs)],
        "mission-sim linucb_hybrid": [ours_episode(env, r, "linucb_hybrid") for r in range(runs)],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--alpha", type=float, default=1.0)
    args = parser.parse_args()
    for label, values in compare(args.scenario, args.runs, args.alpha).items():
        print(
            f"{label:26} final regret per run: mean {np.mean(values):8.1f}  {np.round(values, 1)}"
        )


if __name__ == "__main__":
    main()
