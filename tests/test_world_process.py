"""World processes of the user's own (mission.processes): they act on the world in
both modes, through the calendar, and never on a decision."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from conftest import small_scenario

from mission import run_frames
from mission.config import ScenarioError
from mission.engine.choose import run_engine
from mission.processes import world_process

ROOT = Path(__file__).parents[1]
EXAMPLE = ROOT / "examples" / "world_process"
#: the test storm blows from hour 2 to hour 4 of every run
STORM = (2.0, 4.0)


@world_process("test_storm")
def storm_for_tests(world, rng, *, extra: float = 0.0, link_down: bool = False, start: float = 2.0):
    yield world.after_hours(start)
    for crew in world.crew:
        crew.bar("eva")
        if crew.location == crew.location_code("eva"):
            crew.move_to("habitat")
    for controller in world.ground:
        controller.set_condition(available=not link_down, extra_cost=extra)
    yield world.after_hours(STORM[1] - start)
    for crew in world.crew:
        crew.allow()
    for controller in world.ground:
        controller.set_condition(available=True, extra_cost=0.0)


EVA_OFTEN = {
    # plenty of EVA, so that the storm has crew to bring in
    "sleeping": {"sleeping": 0.9, "habitat": 0.1, "eva": 0.0},
    "habitat": {"sleeping": 0.02, "habitat": 0.88, "eva": 0.1},
    "eva": {"sleeping": 0.0, "habitat": 0.1, "eva": 0.9},
}


def _study(process: dict | None) -> pd.DataFrame:
    scenario = small_scenario(
        clock={"duration_days": 0.25},
        crew={"transitions": EVA_OFTEN},
        world_processes=[{"name": "test_storm", **process}] if process is not None else [],
    )
    return run_frames.frame(run_engine(scenario, 0).columns)


def _in_storm(frame: pd.DataFrame) -> pd.Series:
    return (frame["hours"] >= STORM[0]) & (frame["hours"] < STORM[1])


def test_a_study_mode_process_moves_humans_and_prices_the_link():
    calm = _study(None)
    stormy = _study({"extra": 40.0})
    free_link = _study({"extra": 0.0})
    storm = _in_storm(stormy)
    assert storm.sum() > 20 and (~storm).sum() > 20
    # the calm world has crew on EVA in those hours; the stormy one asks nobody there
    assert (calm.loc[_in_storm(calm), "location"] == "eva").any()
    assert not (storm & (stormy["location"] == "eva")).any()
    # before the storm the world, and the choices of policies that do not see the
    # future, are those without the process (informed_static's table is the
    # oracle's over the whole run, storm included)
    before = (stormy["hours"] < STORM[0]) & (stormy["policy"] != "informed_static")
    pd.testing.assert_frame_equal(stormy[before], calm[before])
    # the same world but for the link's price: random draws the same actors, and a
    # ground controller costs exactly 40 more while the storm blows
    same = (stormy["policy"] == "random") & storm & stormy["actor"].str.startswith("Ground")
    assert same.sum() > 0
    assert (stormy.loc[same, "actor"] == free_link.loc[same, "actor"]).all()
    np.testing.assert_allclose(stormy.loc[same, "cost"], free_link.loc[same, "cost"] + 40.0)
    assert (stormy["regret"] >= 0).all()


def test_a_study_mode_process_can_take_actors_out_of_the_choice():
    down = _study({"link_down": True})
    storm = _in_storm(down)
    assert down.loc[storm, "actor"].str.startswith("Crew").all()
    assert down.loc[storm, "oracle_actor"].str.startswith("Crew").all()
    assert (down["regret"] >= 0).all()
    # outside the storm the ground is asked again
    assert down.loc[~storm, "actor"].str.startswith("Ground").any()


def test_a_process_that_leaves_nobody_available_is_a_clear_error():
    @world_process("test_everyone_out")
    def everyone_out(world, rng):
        yield world.after_hours(1.0)
        for human in world.humans:
            human.set_condition(available=False)

    scenario = small_scenario(world_processes=["test_everyone_out"])
    with pytest.raises(RuntimeError, match="no actor is available"):
        run_engine(scenario, 0)


TASKS = {
    "failures": {"mode": "tasks", "robots": ["R1", "R2"]},
    "tasks": {"default": {"queue": ["navigate", "manipulate"], "repeat": True}},
    "subtasks": [
        {"name": s, "duration_minutes": 10.0, "failure_probability": 0.5}
        for s in ("navigate", "manipulate")
    ],
    "assistance": {"duration": {"crew": {"mean_minutes": 20.0}, "ground": {"mean_minutes": 5.0}}},
    "clock": {"duration_days": 0.3},
}


def test_a_task_mode_process_acts_on_each_policys_world():
    calm = run_frames.frame(run_engine(small_scenario(**TASKS), 0).columns)
    down = run_frames.frame(
        run_engine(
            small_scenario(**TASKS, world_processes=[{"name": "test_storm", "link_down": True}]),
            0,
        ).columns
    )
    storm = _in_storm(down)
    assert storm.sum() > 0
    assert down.loc[storm, "actor"].str.startswith("Crew").all()
    assert calm.loc[_in_storm(calm), "actor"].str.startswith("Ground").any()
    assert not down[["actor", "regret"]].equals(calm[["actor", "regret"]])


def test_unknown_processes_and_parameters_are_refused_with_the_field():
    with pytest.raises(ScenarioError, match=r"world_processes\[0\]\.name.*unknown world process"):
        small_scenario(world_processes=["no_such_storm"])
    with pytest.raises(ScenarioError, match=r"world_processes\[0\]\.windy.*unknown parameter"):
        small_scenario(world_processes=[{"name": "test_storm", "windy": 1}])
    with pytest.raises(ScenarioError, match="appears twice"):
        small_scenario(world_processes=["test_storm", "test_storm"])


def test_only_generator_functions_register():
    with pytest.raises(TypeError, match="generator function"):

        @world_process("test_not_a_process")
        def not_a_process(world, rng):
            return None


@pytest.mark.slow
@pytest.mark.parametrize("name", ["storm_study", "storm_tasks"])
def test_the_example_runs_from_the_cli_and_changes_the_results(name, tmp_path):
    def run(scenario: Path, out: Path) -> pd.DataFrame:
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "mission.cli",
                "--import",
                str(EXAMPLE / "dust_storm.py"),
                str(scenario),
                "--runs",
                "2",
                "--no-figures",
                "--out",
                str(out),
            ],
            capture_output=True,
            text=True,
            cwd=ROOT,
        )
        assert done.returncode == 0, done.stderr
        return pd.read_csv(out / "ledger.csv")

    scenario = EXAMPLE / f"{name}.yaml"
    stormy = run(scenario, tmp_path / "storm")
    calm_file = tmp_path / "calm.yaml"
    text = scenario.read_text()
    calm_file.write_text(text[: text.index("world_processes:")] + text[text.index("runs:") :])
    calm = run(calm_file, tmp_path / "calm")
    assert not stormy[["actor", "regret"]].equals(calm[["actor", "regret"]])


def test_a_negative_extra_cost_is_refused():
    @world_process("test_negative_cost")
    def negative_cost(world, rng):
        yield world.after_hours(1.0)
        world.ground[0].set_condition(extra_cost=-1.0)

    with pytest.raises(ValueError, match="extra_cost must be finite and >= 0"):
        run_engine(small_scenario(world_processes=["test_negative_cost"]), 0)
