"""mission.gym: the study's world as a Gymnasium environment (an optional extra), on the
ask/tell API of mission.asktell: an episode of run s is run s of a study."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from conftest import small_scenario

from mission.engine.choose import run_engine
from mission.run_frames import frame
from policies import registry
from policies.base import Request

gymnasium = pytest.importorskip("gymnasium")
from gymnasium.utils.env_checker import check_env  # noqa: E402

import mission.gym  # noqa: E402 - registers the environment, needs gymnasium

SCENARIO = small_scenario(
    policies=[{"name": "linucb_hybrid"}, {"name": "uninformed_static"}],
    rewards={"noise_sd": 0.1},
    context={"actor": ["time_awake", "stress", "proficiency"]},
)


TASKS = small_scenario(
    failures={"mode": "tasks", "robots": ["R1", "R2", "R3"]},
    subtasks=[
        {"name": s, "duration_minutes": 10.0, "failure_probability": 0.7}
        for s in ("navigate", "manipulate", "handle_sample")
    ],
    tasks={"default": {"queue": ["navigate", "manipulate", "handle_sample"]}},
    assistance={"duration": {"crew": {"distribution": "fixed", "mean_minutes": 30}}},
    policies=[{"name": "linucb_hybrid"}],
    rewards={"noise_sd": 0.1},
    clock={"duration_days": 0.5},
)


@pytest.mark.parametrize("mode", ["study", "tasks"])
def test_the_environment_passes_gymnasiums_checker(mode: str) -> None:
    env = gymnasium.make(mission.gym.ENV_ID, scenario=SCENARIO if mode == "study" else TASKS)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # only the unbounded Box's advice
        check_env(env.unwrapped, skip_render_check=True)


@pytest.mark.parametrize("run", [0, 2])
def test_an_episode_of_run_s_is_run_s_of_the_study(run: int) -> None:
    """linucb_hybrid driven through the environment makes the study's choices and gets
    its rewards, regrets and observed (noisy) rewards, proficiency context included."""
    ledger = frame(run_engine(SCENARIO, run).columns)
    mine = ledger[ledger["policy"] == "linucb_hybrid"]
    assert len(mine) > 50
    env = gymnasium.make(mission.gym.ENV_ID, scenario=SCENARIO).unwrapped
    policy = registry.make("linucb_hybrid")
    setting = env.model.setting({})
    policy.bind(setting, np.random.default_rng(0))
    observation, info = env.reset(seed=run)
    actors, regrets, told = [], [], []
    terminated = False
    while not terminated:
        request = Request(
            observation["subtask"], observation["z"], observation["contexts"], info["available"]
        )
        decision = policy.select(request)
        observation_next, reward, terminated, _, info = env.step(decision.actor)
        policy.update(request, decision, reward)
        actors.append(decision.actor)
        regrets.append(info["regret"])
        told.append(reward)
        observation = observation_next
    names = list(setting.actor_names)
    assert [names[a] for a in actors] == mine["actor"].astype(str).tolist()
    np.testing.assert_allclose(regrets, mine["regret"], rtol=1e-12)
    np.testing.assert_allclose(told, mine["observed_reward"], rtol=1e-12)


def test_reset_without_a_seed_plays_the_next_run_and_a_busy_actor_is_refused() -> None:
    env = gymnasium.make(mission.gym.ENV_ID, scenario=SCENARIO).unwrapped
    assert env.reset()[1]["run"] == 0 and env.reset()[1]["run"] == 1
    with pytest.raises(ValueError, match="cannot be asked now"):
        env.step(7)


@pytest.mark.parametrize("feedback", ["on_completion", "immediate"])
def test_a_task_mode_episode_is_the_study_run_with_rewards_told_when_help_ends(
    feedback: str,
) -> None:
    """linucb_hybrid, updated with the rewards as ``info["told"]`` hands them over (by
    request), makes the task-mode study's choices in its world, busy actors included."""
    scenario = TASKS.model_copy(
        update={"assistance": TASKS.assistance.model_copy(update={"feedback": feedback})}
    )
    ledger = frame(run_engine(scenario, 1).columns)
    env = gymnasium.make(mission.gym.ENV_ID, scenario=scenario).unwrapped
    policy = registry.make("linucb_hybrid")
    policy.bind(env.model.setting({}), np.random.default_rng(0))
    observation, info = env.reset(seed=1)
    asked, actors, late, busy, terminated = {}, [], 0, 0, False
    while not terminated:
        request = Request(
            observation["subtask"], observation["z"], observation["contexts"], info["available"]
        )
        busy += not info["available"].all()
        decision = policy.select(request)
        asked[len(actors)] = (request, decision)
        actors.append(decision.actor)
        observation, reward, terminated, _, info = env.step(decision.actor)
        late += any(event != info["event"] for event in info["told"])
        assert reward == pytest.approx(sum(info["told"].values()))
        for event, told in info["told"].items():
            policy.update(*asked[event], told)
    names = list(env.model.setting({}).actor_names)
    assert [names[a] for a in actors] == ledger["actor"].astype(str).tolist()
    assert busy > 0  # the mask was in play
    assert (late > 0) == (feedback == "on_completion")


def test_giving_up_a_task_mode_episode_unwinds_its_world() -> None:
    env = gymnasium.make(mission.gym.ENV_ID, scenario=TASKS).unwrapped
    env.reset(seed=0)
    thread = env._run._thread
    env.step(int(np.argmax(env._run.available())))
    env.reset(seed=0)
    thread.join(timeout=5)
    assert not thread.is_alive()
    env.close()


@pytest.mark.slow
def test_the_example_drives_the_environment_with_mabwiser(tmp_path) -> None:
    pytest.importorskip("mabwiser")
    import importlib.util
    from pathlib import Path

    path = Path(__file__).parents[1] / "examples" / "gym" / "mabwiser_linucb.py"
    spec = importlib.util.spec_from_file_location("mabwiser_linucb", path)
    example = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(example)
    scenario = tmp_path / "small.yaml"
    scenario.write_text(
        "name: small\nactors: {crew: 2, ground: 2}\nclock: {duration_days: 0.5}\nruns: 2\n"
    )
    out = example.compare(str(scenario), 2)
    assert [len(v) for v in out.values()] == [2, 2]
    assert all(r >= 0 for v in out.values() for r in v)
