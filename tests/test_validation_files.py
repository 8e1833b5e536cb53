"""Hostile files and command lines at validate: YAML bombs, overrides, prior ledgers,
sweep folder names, and a scenario that names a scheduler."""

from __future__ import annotations

import json
import os
import socket
import time
from pathlib import Path

import pytest
import yaml

from mission.cli import main
from mission.config import (
    MAX_DEPTH,
    MAX_FILE_BYTES,
    MAX_NODES,
    ScenarioError,
    cell_name_is_safe,
    expand_sweep,
    load_scenario,
)
from mission.study import run_study
from tests.conftest import small_scenario

HEAD = "name: y\nactors: {crew: 1}\n"


def _problems(path: Path, overrides: dict | None = None) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return str(info.value).splitlines()


# --------------------------------------------------------------------------------------
# YAML bombs: each refused with a message, in well under a second


def _alias_bomb() -> str:
    # nine levels of ten aliases each: 10^9 strings once expanded, 400 bytes of text
    text = HEAD + 'a0: &a0 ["x", "x", "x", "x", "x", "x", "x", "x", "x", "x"]\n'
    for i in range(1, 9):
        text += f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 10)}]\n"
    return text


def test_alias_bomb_refused_fast(tmp_path):
    f = tmp_path / "bomb.yaml"
    f.write_text(_alias_bomb())
    assert f.stat().st_size < 1024
    started = time.perf_counter()
    (line,) = _problems(f)
    assert time.perf_counter() - started < 2.0
    # a3 is the first anchor past 100,000 expanded values (a4 alone has 10^5 strings)
    assert line == (
        f"{f}:7: more than {MAX_NODES:,} values once aliases (*name) are expanded "
        f"(expected at most {MAX_NODES:,}; an alias repeats its whole anchor)"
    )


@pytest.mark.slow
def test_deep_nesting_refused_fast(tmp_path):
    f = tmp_path / "deep.yaml"
    f.write_text(HEAD + "description: " + "[" * 100_000 + "]" * 100_000 + "\n")
    started = time.perf_counter()
    (line,) = _problems(f)
    assert time.perf_counter() - started < 2.0
    assert line == (
        f"{f}:3: mappings and lists nested more than {MAX_DEPTH} deep "
        f"(expected at most {MAX_DEPTH} levels)"
    )
    g = tmp_path / "deep_blocks.yaml"
    g.write_text(HEAD + "description:\n" + "".join(f"{' ' * i}k{i}:\n" for i in range(1, 200)))
    assert "nested more than" in _problems(g)[0]


def test_nesting_and_aliases_within_the_limits_still_load(tmp_path):
    # anchors and aliases are plain YAML; a scenario may well reuse a block
    f = tmp_path / "ok.yaml"
    f.write_text(
        "name: y\nactors:\n  crew: [Hab-1]\n  ground: [Earth-1]\n"
        "crew:\n  transitions: &t\n"
        "    sleeping: {sleeping: 0.99, habitat: 0.01, eva: 0.0}\n"
        "    habitat: {sleeping: 0.01, habitat: 0.98, eva: 0.01}\n"
        "    eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}\n"
        "description: " + "[" * (MAX_DEPTH - 1) + "]" * (MAX_DEPTH - 1) + "\n"
    )
    with pytest.raises(ScenarioError, match="description: got a list"):
        load_scenario(f)  # past the structure checks, to the model's own type check


def test_file_size_bounded(tmp_path):
    f = tmp_path / "big.yaml"
    f.write_text(HEAD + "# " + "x" * MAX_FILE_BYTES + "\n")
    started = time.perf_counter()
    assert _problems(f) == [
        f"{f}: is larger than {MAX_FILE_BYTES:,} bytes "
        f"(expected a scenario file of at most {MAX_FILE_BYTES:,} bytes)"
    ]
    assert time.perf_counter() - started < 2.0


def test_special_file_refused():
    # /dev/zero never ends: reading it would hang
    assert _problems(Path("/dev/zero")) == [
        "/dev/zero: is not a regular file (expected a scenario YAML file)"
    ]


# --------------------------------------------------------------------------------------
# command-line overrides


def test_override_does_not_hide_an_invalid_file_value(tmp_path):
    f = tmp_path / "o.yaml"
    f.write_text(HEAD + "runs: 0\n")
    assert _problems(f, {"runs": 3}) == [
        f"{f}:3: runs: got 0 (expected a whole number >= 1 and <= 1000000)"
    ]


def test_overrides_validated_and_said_to_come_from_the_command_line(tmp_path):
    f = tmp_path / "o.yaml"
    f.write_text(HEAD + "runs: 2\n")
    assert sorted(_problems(f, {"runs": -1, "seed": -2})) == [
        f"command line, overriding {f}: runs: got -1 (expected a whole number >= 1 and <= 1000000)",
        f"command line, overriding {f}: seed: got -2 (expected a whole number >= 0 and <= 2**63 - 1)",
    ]
    # a valid override over a valid file wins
    assert load_scenario(f, {"runs": 5}).runs == 5


def test_cli_override_message(tmp_path, capsys):
    f = tmp_path / "o.yaml"
    f.write_text(HEAD)
    assert main([str(f), "--runs", "0", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"command line, overriding {f}: runs: got 0 (expected a whole number >= 1 and <= 1000000)\n"
    )
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------------------
# prior ledgers


@pytest.fixture(scope="module")
def ledger(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prior")
    run_study(small_scenario(runs=1, clock={"duration_days": 0.05}), out, jobs=1)
    return out / "ledger.csv"


def _prior_file(tmp_path: Path, prior, actors: str = "{crew: 2, ground: 2}") -> Path:
    f = tmp_path / "p.yaml"
    f.write_text(
        f"name: p\nactors: {actors}\npolicies:\n  - random\n"
        f"  - name: linucb_hybrid\n    prior: {json.dumps(prior)}\n"
    )
    return f


def test_prior_ledger_that_fits_is_accepted(tmp_path, ledger):
    s = load_scenario(_prior_file(tmp_path, str(ledger)))
    assert s.policies[1].params["prior"] == str(ledger)


def test_prior_missing_file(tmp_path):
    missing = tmp_path / "nope.csv"
    f = _prior_file(tmp_path, str(missing))
    (line,) = _problems(f)
    assert line.startswith(f"{f}:6: policies[1].prior: got '{missing}': no such file (expected ")


def test_prior_not_a_ledger(tmp_path):
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    f = _prior_file(tmp_path, [str(other)])
    (line,) = _problems(f)
    assert line.startswith(
        f"{f}:6: policies[1].prior[0]: got '{other}': lacks the column(s) subtask, actor, "
        "observed_reward, z_season"
    )


def test_prior_with_actors_the_scenario_lacks(tmp_path, ledger):
    f = _prior_file(tmp_path, str(ledger), actors="{crew: [Hab-1], ground: 2}")
    (line,) = _problems(f)
    assert f"{f}:6: policies[1].prior: got '{ledger}': names actor(s) 'Crew-" in line
    assert "(expected a ledger of this scenario's actors: Hab-1, Ground-1, Ground-2)" in line


def test_prior_with_subtasks_the_scenario_lacks(tmp_path, ledger):
    f = _prior_file(tmp_path, str(ledger))
    f.write_text(f.read_text() + "subtasks: [navigate]\n")
    (line,) = _problems(f)
    assert "policies[1].prior: got" in line and "names subtask type(s) " in line


# --------------------------------------------------------------------------------------
# sweep cell folder names


HOSTILE_VALUES = [
    "/etc/passwd",
    "..",
    "../../x",
    "a\\b",
    "C:\\evil",
    "x" * 500,
    "Ωmega",
    "日本",
    "",
    " ",
    ".hidden",
    "A",
    "a",
]


def _assert_safe(out: Path, names: list[str]) -> None:
    assert len(set(n.casefold() for n in names)) == len(names), names
    for name in names:
        assert cell_name_is_safe(name), name
        assert not Path(name).is_absolute() and ".." not in name
        assert "/" not in name and "\\" not in name and name
        assert (out / name).resolve().parent == out.resolve()


def test_hostile_sweep_values_give_safe_distinct_slugs(tmp_path):
    cells = expand_sweep(small_scenario(sweep={"grid": {"description": HOSTILE_VALUES}}, runs=1))
    assert len(cells) == len(HOSTILE_VALUES)
    _assert_safe(tmp_path, [c.name for c in cells])
    assert [c.values["description"] for c in cells] == HOSTILE_VALUES


def test_hostile_sweep_key_cannot_leave_out(tmp_path):
    # a key inside a table: its last part is an actor name written as an absolute path
    data = {
        "name": "k",
        "actors": {"crew": 1},
        "schedule": {"timeline": [{"start_hour": 0, "location": "habitat"}]},
        "sweep": {"grid": {"schedule.offset_hours./tmp/evil": [1, 2]}},
    }
    f = tmp_path / "k.yaml"
    f.write_text(yaml.safe_dump(data))
    text = "\n".join(_problems(f))
    assert "got '/tmp/evil' (expected a name of 1 to 64 characters" in text


def test_many_keys_fall_back_to_the_cell_position(tmp_path):
    # each part is short; together they pass the longest folder name
    grid = {
        "description": ["x" * 39, "y" * 39],
        "rewards.noise_sd": [0.5],
        "rewards.asleep_penalty": [90.0],
        "rewards.eva_penalty": [9.0],
        "humans.meal_mean_hours": [3.5],
        "humans.stress_mean_hours": [4.5],
        "humans.proficiency_step": [0.2],
        "humans.proficiency_start": [1.5],
        "humans.stress_per_change": [2.0],
        "humans.stress_decay_per_tick": [0.2],
    }
    names = [c.name for c in expand_sweep(small_scenario(sweep={"grid": grid}, runs=1))]
    assert names == ["cell-0", "cell-1"]
    _assert_safe(tmp_path, names)


def test_cell_names_shipped_scenarios_unchanged():
    # scalar slugs keep the names they always had (existing folders still resume)
    s = load_scenario(Path(__file__).resolve().parent.parent / "scenarios" / "scaling.yaml")
    names = [c.name for c in expand_sweep(s)]
    assert all(cell_name_is_safe(n) for n in names)
    assert names[0].startswith(("crew=", "ground=", "actors="))


# --------------------------------------------------------------------------------------
# a scenario never makes mission-sim connect to a scheduler


@pytest.mark.slow
def test_run_with_scheduler_in_file_connects_nowhere(tmp_path, capsys):
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen(1)
    listener.settimeout(0.3)
    port = listener.getsockname()[1]
    f = tmp_path / "d.yaml"
    f.write_text(HEAD + f"executor: {{dask: 'tcp://127.0.0.1:{port}'}}\n")
    try:
        assert main([str(f), "--out", str(tmp_path / "out"), "--no-figures"]) == 2
        with pytest.raises(TimeoutError):
            listener.accept()  # nobody connected
    finally:
        listener.close()
    err = capsys.readouterr().err
    assert f"{f}:3: executor.dask: got 'tcp://127.0.0.1:{port}' (expected no scheduler" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "folder", ["/etc", "../up", "results/../../x", "~/x", "C:\\x", "a//b", "a b"]
)
def test_output_dir_cannot_leave_the_current_folder(tmp_path, folder):
    f = tmp_path / "o.yaml"
    f.write_text(HEAD + f"output: {{dir: {json.dumps(folder)}}}\n")
    (line,) = _problems(f)
    assert line.startswith(f"{f}:3: output.dir: got {folder!r} (expected a relative folder below")
    assert "choose any other folder with --out" in line


def test_output_dir_relative_is_kept(tmp_path):
    f = tmp_path / "o.yaml"
    f.write_text(HEAD + "output: {dir: results/mars_1}\n")
    assert load_scenario(f).output.dir == "results/mars_1"


def test_prior_that_is_a_fifo_or_a_device_is_named_so(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    for special, kind in ((fifo, "a named pipe (FIFO)"), (Path("/dev/zero"), "a character device")):
        f = _prior_file(tmp_path, str(special))
        (line,) = _problems(f)
        assert line.startswith(
            f"{f}:6: policies[1].prior: got '{special}': is {kind}, not a ledger file or folder "
            "(expected "
        ), line
