"""Hostile scenarios are refused at validate with FILE:LINE, before anything runs.

Names that reach a file, numbers (finite, physically bounded), policy parameters
against their declarations, a scenario that names a Dask scheduler, and the
crossover pair. Each case is a tiny YAML file; the expected line is worked out
from the file's text.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from mission.config import NAME_MAX, ScenarioError, check_name, dump_yaml, load_scenario
from policies import registry

# A name refused, and why: the traps beyond commas, quotes and newlines.
HOSTILE_NAMES = [
    "Hab,1",  # a CSV separator
    'Hab"1',  # a CSV quote
    "Hab\n1",  # a record separator
    "Hab\x071",  # a control character
    " Hab",  # leading space (pandas keeps it, a shell does not)
    "Hab ",  # trailing space
    "",  # empty
    "NA",  # pandas reads these as missing ...
    "nan",
    "NaN",
    "null",
    "NULL",
    "None",
    "N/A",
    "NaT",
    "True",  # ... or as booleans ...
    "false",
    "1",  # ... or as numbers
    "1e3",
    "inf",
    "-inf",
    "Infinity",
    "x" * (NAME_MAX + 1),  # very long
    "/tmp/evil",  # a path
    "..",
    "Hàb",  # unicode
    "Hab\u200b",  # a zero-width space
]


def _write(tmp_path: Path, data: dict, name: str = "s.yaml") -> Path:
    path = tmp_path / name
    path.write_text(dump_yaml(data, default_flow_style=False, allow_unicode=True))
    return path


def _problems(path: Path) -> list[str]:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    lines = str(info.value).splitlines()
    assert lines and len(lines) == len(info.value.problems)
    return lines


def _line_of(path: Path, needle: str) -> int:
    """1-based line of the first line of ``path`` containing ``needle``."""
    for i, line in enumerate(path.read_text().splitlines(), 1):
        if needle in line:
            return i
    raise AssertionError(f"{needle!r} not in {path}")


@pytest.mark.parametrize("name", HOSTILE_NAMES)
def test_check_name_refuses_hostile_names(name: str):
    with pytest.raises(ValueError, match=r"^got .* \(expected .*allowed characters: "):
        check_name(name)


@pytest.mark.parametrize("name", ["Crew-1", "Hab_2", "a", "Earth.3", "x" * NAME_MAX, "nan2"])
def test_check_name_accepts_safe_names(name: str):
    assert check_name(name) == name


@pytest.mark.parametrize(
    ("where", "build", "path"),
    [
        ("actor", lambda n: {"actors": {"crew": ["Hab-1", n]}}, "actors.crew[1].name"),
        (
            "actor mapping",
            lambda n: {"actors": [{"name": n, "kind": "ground"}]},
            "actors[0].name",
        ),
        ("subtask", lambda n: {"actors": {"crew": 1}, "subtasks": ["nav", n]}, "subtasks[1].name"),
        (
            "robot",
            lambda n: {"actors": {"crew": 1}, "failures": {"robots": [n]}},
            "failures.robots[0]",
        ),
        (
            "policy label",
            lambda n: {"actors": {"crew": 1}, "policies": [{"name": "random", "label": n}]},
            "policies[0].label",
        ),
        ("scenario name", lambda n: {"actors": {"crew": 1}, "name": n}, "name"),
    ],
)
@pytest.mark.parametrize("name", ["Hab,1", "NA", "1e3", " Hab", "/tmp/evil"])
def test_hostile_name_refused_at_its_line(tmp_path, where, build, path, name):
    data = {"name": "hostile", **build(name)}
    data = {"name": data.pop("name"), **data}
    f = _write(tmp_path, data)
    lines = _problems(f)
    shown = repr(name)
    ours = [ln for ln in lines if f": {path}: got {shown} (expected " in ln]
    assert ours, lines
    assert re.match(rf"^{re.escape(str(f))}:\d+: ", ours[0]), ours[0]
    assert "allowed characters: letters A-Z a-z, digits 0-9, '_', '.', '-'" in ours[0]


def test_task_mode_goal_and_task_names_are_checked(tmp_path):
    data = {
        "name": "tasks",
        "actors": {"crew": 1},
        "subtasks": ["nav"],
        "failures": {"mode": "tasks"},
        "tasks": {
            "default": {
                "goals": [{"name": "Goal,1", "tasks": [{"name": "null", "subtasks": ["nav"]}]}]
            }
        },
    }
    f = _write(tmp_path, data)
    text = "\n".join(_problems(f))
    assert f"{f}:{_line_of(f, 'Goal,1')}: tasks.default.goals[0].name: got 'Goal,1'" in text
    assert f"{f}:{_line_of(f, 'null')}: tasks.default.goals[0].tasks[0].name: got 'null'" in text


# --------------------------------------------------------------------------------------
# numbers: finite, physically bounded, the bound in the message

NUMBERS = [
    ("clock", "tick_minutes", float("inf"), "a finite number >= 0.1 and <= 1440"),
    ("clock", "tick_minutes", float("nan"), "a finite number >= 0.1 and <= 1440"),
    ("clock", "duration_days", 1e308, "a finite number > 0 and <= 100000"),
    ("clock", "hours_per_day", float("inf"), "a finite number >= 1 and <= 8760"),
    ("clock", "days_per_year", -1.0, "a finite number >= 1 and <= 100000"),
    ("clock", "start_day", float("-inf"), "a finite number >= 0 and <= 1000000"),
    ("rewards", "noise_sd", float("inf"), "a finite number >= 0 and <= 1000000"),
    ("rewards", "population_seed", -1, "a whole number >= 0 and <= 2**63 - 1"),
    ("rewards", "asleep_penalty", 1e300, "a finite number >= 0 and <= 1000000"),
    ("humans", "meal_mean_hours", 1e-9, "a finite number >= 0.01 and <= 1000000000000"),
    ("humans", "stress_decay_per_tick", float("nan"), "a finite number >= 0 and <= 1000000"),
    ("ground", "on_duty_hours", float("inf"), "a finite number >= 0.01 and <= 1000000000000"),
    ("failures", "every_ticks", 10**12, "a whole number >= 1 and <= 10000000"),
    ("analysis", "z", float("inf"), "a finite number > 0 and <= 100"),
    ("output", "trace_run", -1, "a whole number >= 0 and <= 1000000"),
]


@pytest.mark.parametrize(("block", "key", "value", "expected"), NUMBERS)
def test_numbers_finite_and_bounded(tmp_path, block, key, value, expected):
    f = _write(tmp_path, {"name": "n", "actors": {"crew": 1}, block: {key: value}})
    lines = _problems(f)
    line = _line_of(f, f"{key}:")
    assert (
        f"{f}:{line}: {block}.{key}: got " in lines[0] and f"(expected {expected})" in lines[0]
    ), lines


@pytest.mark.parametrize(
    ("key", "value", "expected"),
    [
        ("seed", -3, "a whole number >= 0 and <= 2**63 - 1"),
        ("seed", 2**64, "a whole number >= 0 and <= 2**63 - 1"),
        ("runs", 10**9, "a whole number >= 1 and <= 1000000"),
    ],
)
def test_top_level_numbers_bounded(tmp_path, key, value, expected):
    f = _write(tmp_path, {"name": "n", "actors": {"crew": 1}, key: value})
    assert _problems(f) == [f"{f}:{_line_of(f, key)}: {key}: got {value} (expected {expected})"]


def test_option_numbers_bounded(tmp_path):
    data = {
        "name": "o",
        "actors": {"crew": 1, "ground": 1},
        "failures": {"mode": "tasks"},
        "subtasks": [{"name": "nav", "duration_minutes": 1e-6}],
        "tasks": {"default": {"queue": ["nav"]}, "duration_cv": float("inf")},
        "assistance": {"duration": {"crew": {"mean_minutes": float("nan")}}},
        "light_time": {"mars_radius_au": float("inf")},
        "drift": {"step_hours": 1e-9},
    }
    f = _write(tmp_path, data)
    text = "\n".join(_problems(f))
    for path, expected in [
        ("subtasks[0].duration_minutes", "a finite number >= 0.01 and <= 525600"),
        ("tasks.duration_cv", "a finite number > 0 and <= 100"),
        ("assistance.duration.crew.mean_minutes", "a finite number >= 0 and <= 525600"),
        ("light_time.mars_radius_au", "a finite number > 0 and <= 100"),
        ("drift.step_hours", "a finite number >= 0.01 and <= 8760"),
    ]:
        assert re.search(
            rf"{re.escape(str(f))}:\d+: {re.escape(path)}: got .*\(expected {re.escape(expected)}\)",
            text,
        ), (
            path,
            text,
        )


def test_ticks_per_run_bounded(tmp_path):
    # each value is in range, their product is not: 36,500 days of 6-second ticks
    f = _write(
        tmp_path,
        {
            "name": "t",
            "actors": {"crew": 1},
            "clock": {"tick_minutes": 0.1, "duration_days": 36500},
        },
    )
    (line,) = _problems(f)
    assert line.startswith(
        f"{f}:{_line_of(f, 'clock')}: clock: duration_days x hours_per_day / tick_minutes is "
    )
    assert "(expected at most 10,000,000 ticks per run" in line


def test_actor_and_subtask_counts_bounded_before_expansion(tmp_path):
    import time

    f = _write(tmp_path, {"name": "c", "actors": {"crew": 10**9}, "subtasks": 10**9})
    started = time.perf_counter()
    text = "\n".join(_problems(f))
    assert time.perf_counter() - started < 2.0  # nothing of size 10^9 was built
    assert (
        f"{f}:3: actors.crew: got 1000000000 (expected a count >= 0 or a list of names, at most 1000)"
        in text
    )
    assert (
        f"{f}:4: subtasks: got 1000000000 (expected a number of subtask types from 1 to 1000"
        in text
    )


def test_runs_the_ledger_could_never_hold_refused_with_estimate(tmp_path):
    # 1,000,000 runs x 5 policies x 2,071 events (7 sols of 5-minute ticks): ~2.6 PB
    f = _write(tmp_path, {"name": "r", "actors": {"crew": 2}, "runs": 1_000_000})
    (line,) = _problems(f)
    assert line.startswith(
        f"{f}:{_line_of(f, 'runs')}: runs: got 1000000 runs: the ledger would hold about 1.04e+10 rows"
    )
    assert "(expected at most 1 TB" in line


# --------------------------------------------------------------------------------------
# policy parameters against their declarations


def _policy_file(tmp_path: Path, policy: dict) -> Path:
    return _write(
        tmp_path,
        {
            "name": "p",
            "actors": {"crew": 1},
            "policies": ["random", "uninformed_static", "informed_static", policy],
        },
    )


@pytest.mark.parametrize(
    ("policy", "key", "shown", "expected"),
    [
        ({"name": "linucb_hybrid", "alpha": "high"}, "alpha", "'high'", "a number > 0 and <= 1000"),
        (
            {"name": "linucb_hybrid", "alpha": float("nan")},
            "alpha",
            "nan",
            "a number > 0 and <= 1000",
        ),
        (
            {"name": "linucb_disjoint", "alpha": float("inf")},
            "alpha",
            "inf",
            "a number > 0 and <= 1000",
        ),
        ({"name": "klempucb", "c": float("nan")}, "c", "nan", "a number > 0 and <= 1000"),
        (
            {"name": "klempucb", "reward_max": float("inf")},
            "reward_max",
            "inf",
            "a number > 0 and <= 1000000",
        ),
        ({"name": "klempucb", "bins": 2.5}, "bins", "2.5", "a whole number >= 1 and <= 10000"),
        ({"name": "klempucb", "bins": True}, "bins", "True", "a whole number >= 1 and <= 10000"),
        ({"name": "lints", "v": -1}, "v", "-1", "a number > 0 and <= 1000"),
        ({"name": "epsilon_greedy", "epsilon": 2}, "epsilon", "2", "a number >= 0 and <= 1"),
        ({"name": "linucb_discounted", "gamma": 0}, "gamma", "0", "a number > 0 and <= 1"),
        ({"name": "linucb_hybrid", "intercept": "yes"}, "intercept", "'yes'", "true or false"),
        ({"name": "lints", "prior": 3}, "prior", "3", "a ledger file path or a list of them"),
    ],
)
def test_policy_parameters_checked_against_declarations(tmp_path, policy, key, shown, expected):
    f = _policy_file(tmp_path, policy)
    assert _problems(f) == [
        f"{f}:{_line_of(f, f'{key}:')}: policies[3].{key}: got {shown} (expected {expected})"
    ]


def test_every_builtin_bound_names_a_real_parameter():
    for name, bounds in registry.BUILTIN_BOUNDS.items():
        declared = registry.declared_parameters(registry.get(name))
        assert set(bounds) <= set(declared), name
        for key in bounds:
            assert declared[key].kind in ("number", "whole number"), (name, key)


def test_third_party_policy_gets_type_checks_from_its_signature(tmp_path, monkeypatch):
    import policies.base as base

    class Plain(base.BaseSelector):
        """A third-party selector: no declared bounds."""

        def __init__(self, k: int = 1, scale: float = 1.0, verbose: bool = False, tag="x"):
            self.k, self.scale, self.verbose, self.tag = k, scale, verbose, tag

    registry.names()
    monkeypatch.setitem(registry._BUILTIN, "plain_for_test", Plain)
    f = _policy_file(
        tmp_path, {"name": "plain_for_test", "k": "two", "scale": float("inf"), "tag": 5}
    )
    text = "\n".join(_problems(f))
    assert "policies[3].k: got 'two' (expected a whole number)" in text
    assert "policies[3].scale: got inf (expected a number)" in text
    assert "tag" not in text  # a str default: any value goes to the constructor
    f = _policy_file(tmp_path, {"name": "plain_for_test", "k": 3, "scale": 0.5, "verbose": True})
    assert load_scenario(f).policies[3].params == {"k": 3, "scale": 0.5, "verbose": True}


def test_unknown_parameter_still_refused(tmp_path):
    f = _policy_file(tmp_path, {"name": "linucb_hybrid", "alfa": 1.0})
    (line,) = _problems(f)
    assert (
        "policies[3].alfa: policy 'linucb_hybrid' takes no parameter 'alfa' (did you mean 'alpha'?"
        in line
    )


def test_policies_command_shows_declared_bounds(capsys):
    from mission.cli import main

    rows = {name: params for name, _, params in registry.describe()}
    assert rows["linucb_discounted"]["gamma"].expected == "a number > 0 and <= 1"
    assert rows["klempucb"]["bins"].expected == "a whole number >= 1 and <= 10000"
    assert main(["policies"]) == 0
    out = capsys.readouterr().out
    # rich may wrap a cell at spaces; the words are there, in order, in the row
    assert "gamma=0.99" in out and "(a number > 0" in out


# --------------------------------------------------------------------------------------
# a scenario cannot choose a Dask scheduler


def test_scenario_cannot_choose_a_scheduler(tmp_path):
    f = _write(
        tmp_path,
        {"name": "d", "actors": {"crew": 1}, "executor": {"dask": "tcp://203.0.113.9:8786"}},
    )
    (line,) = _problems(f)
    assert line.startswith(
        f"{f}:{_line_of(f, 'dask')}: executor.dask: got 'tcp://203.0.113.9:8786' (expected no scheduler"
    )
    assert "--scheduler tcp://203.0.113.9:8786" in line
    # an empty executor block (older files) still reads
    g = _write(tmp_path, {"name": "d", "actors": {"crew": 1}, "executor": {}}, "g.yaml")
    assert load_scenario(g).executor.dask is None


# --------------------------------------------------------------------------------------
# the crossover pair names policies of the scenario


def test_crossover_policies_must_be_labels(tmp_path):
    data = {
        "name": "x",
        "actors": {"crew": 1},
        "policies": ["random", {"name": "linucb_hybrid", "label": "hyb"}],
        "analysis": {"crossover_policy": "hybrid", "crossover_reference": "random"},
    }
    f = _write(tmp_path, data)
    assert _problems(f) == [
        f"{f}:{_line_of(f, 'crossover_policy')}: analysis.crossover_policy: got 'hybrid' "
        "(expected the label of one of this scenario's policies: random, hyb)"
    ]
    data["analysis"]["crossover_policy"] = "hyb"
    assert load_scenario(_write(tmp_path, data)).analysis.crossover_policy == "hyb"
    # the defaults may name policies the scenario does not run (no crossover then)
    data.pop("analysis")
    load_scenario(_write(tmp_path, data))


def test_true_false_are_not_numbers(tmp_path):
    # YAML's true would pass as 1 run; false as a zero-length tick
    f = _write(
        tmp_path,
        {"name": "b", "actors": {"crew": 1}, "runs": True, "clock": {"tick_minutes": False}},
    )
    assert sorted(_problems(f)) == sorted(
        [
            f"{f}:{_line_of(f, 'runs')}: runs: got true (expected a whole number >= 1 and <= 1000000)",
            f"{f}:{_line_of(f, 'tick_minutes')}: clock.tick_minutes: got false "
            "(expected a finite number >= 0.1 and <= 1440)",
        ]
    )


def test_sweep_cells_bounded(tmp_path):
    grid = {
        "rewards.noise_sd": [0.1 * i for i in range(40)],
        "humans.meal_mean_hours": [1.0 + i for i in range(30)],
    }
    f = _write(tmp_path, {"name": "s", "actors": {"crew": 1}, "sweep": {"grid": grid}})
    assert _problems(f) == [
        f"{f}:{_line_of(f, 'grid')}: sweep.grid: got 1200 cells (expected at most 1000 cells per sweep)"
    ]


def test_third_party_policy_may_declare_its_bounds(tmp_path, monkeypatch):
    import policies.base as base

    class Declared(base.BaseSelector):
        """A third-party selector with declared bounds."""

        parameter_bounds = {"k": registry.Bound(1, 10)}

        def __init__(self, k: int = 2):
            self.k = k

    registry.names()
    monkeypatch.setitem(registry._BUILTIN, "declared_for_test", Declared)
    f = _policy_file(tmp_path, {"name": "declared_for_test", "k": 20})
    assert _problems(f) == [
        f"{f}:{_line_of(f, 'k:')}: policies[3].k: got 20 (expected a whole number >= 1 and <= 10)"
    ]


def _text_file(tmp_path: Path, body: str) -> Path:
    """A scenario written as text: the number forms below are what a user types."""
    path = tmp_path / "typed.yaml"
    path.write_text("name: typed\nactors: {crew: 1, ground: 1}\n" + body)
    return path


@pytest.mark.parametrize(
    ("body", "path", "told"),
    [
        (
            "seed: 010\n",
            "seed",
            "got 010: a leading zero, YAML 1.1 reads it as the octal number 8 "
            "(expected a decimal number: write 10 without the leading zero, or 8 if you meant octal",
        ),
        (
            "seed: 08\n",
            "seed",
            "got 08: a leading zero, YAML 1.1 reads it as text (expected a "
            "decimal number: write 8 without the leading zero",
        ),
        (
            "seed: 0x10\n",
            "seed",
            "got 0x10: a hexadecimal number, 16 in decimal (expected a decimal number: write 16",
        ),
        (
            "seed: 0o10\n",
            "seed",
            "got 0o10: an octal number, 8 in decimal (expected a decimal number: write 8",
        ),
        (
            "seed: 0b101\n",
            "seed",
            "got 0b101: a binary number, 5 in decimal (expected a decimal number: write 5",
        ),
        (
            "runs: 1:00\n",
            "runs",
            "got 1:00: a YAML 1.1 base-60 number, read as 60 (expected a decimal number: write 60",
        ),
        (
            "clock:\n  duration_days: 1:30.5\n",
            "clock.duration_days",
            "got 1:30.5: a YAML 1.1 "
            "base-60 number, read as 90.5 (expected a decimal number: write 90.5",
        ),
        (
            "policies:\n  - {name: klempucb, bins: 012}\n",
            "policies[0].bins",
            "got 012: a leading zero, YAML 1.1 reads it as the octal number 10",
        ),
    ],
)
def test_non_decimal_number_forms_refused_with_the_decimal_meant(tmp_path, body, path, told):
    f = _text_file(tmp_path, body)
    (line,) = _problems(f)
    assert line.startswith(f"{f}:{2 + body.count(chr(10))}: {path}: {told}"), line


@pytest.mark.parametrize(
    ("body", "path", "told"),
    [
        (
            'seed: "7"\n',
            "seed",
            "got '7' (expected a whole number >= 0 and <= 2**63 - 1; "
            "write 7 without quotes: a quoted value is text)",
        ),
        (
            "clock: {tick_minutes: '5'}\n",
            "clock.tick_minutes",
            "got '5' (expected a finite number >= 0.1 and <= 1440; write 5 without quotes",
        ),
        (
            'policies: [{name: linucb_hybrid, alpha: "1.0"}]\n',
            "policies[0].alpha",
            "got '1.0' (expected a number > 0 and <= 1000; write 1.0 without quotes",
        ),
        (
            'actors: {crew: "2"}\n',
            "actors.crew",
            "got '2' (expected a count >= 0 or a list of names; write 2 without quotes",
        ),
        (
            'subtasks: "3"\n',
            "subtasks",
            "got '3' (expected a number of subtask types from 1 to "
            "1000, or a list of names; write 3 without quotes",
        ),
        (
            "runs: 6.0\n",
            "runs",
            "got 6.0 (expected a whole number >= 1 and <= 1000000; write 6: "
            "a whole number is written without a decimal point)",
        ),
        (
            "seed: 7e0\n",
            "seed",
            "got 7.0 (expected a whole number >= 0 and <= 2**63 - 1; write 7: a whole number",
        ),
        (
            "failures: {every_ticks: 2.0}\n",
            "failures.every_ticks",
            "got 2.0 (expected a whole number >= 1 and <= 10000000; write 2:",
        ),
        (
            "policies: [{name: klempucb, bins: 7e0}]\n",
            "policies[0].bins",
            "got 7.0 (expected a whole number >= 1 and <= 10000; write 7:",
        ),
        (
            "actors: {crew: 2.0}\n",
            "actors.crew",
            "got 2.0 (expected a count >= 0 or a list of names; write 2:",
        ),
    ],
)
def test_one_rule_for_quoted_numbers_and_whole_numbers_with_a_point(tmp_path, body, path, told):
    # the rule is the same for every field: a quoted number is text, and a whole-number
    # field takes digits only
    f = _text_file(tmp_path, body.replace("actors: {crew: 1, ground: 1}\n", ""))
    if body.startswith("actors:"):
        f.write_text("name: typed\n" + body)
    lines = _problems(f)
    assert any(f": {path}: {told}" in ln for ln in lines), lines


def test_exponents_are_numbers_and_resolved_files_read_back(tmp_path):
    # YAML 1.1 reads 1e-2 as the text '1e-2'; every other reader of the file, a number
    f = _text_file(
        tmp_path,
        "clock: {duration_days: 1e-2, tick_minutes: 5}\n"
        "policies: [{name: linucb_disjoint, alpha: 5E-1}]\n"
        "description: '08 0o10'\n",
    )
    s = load_scenario(f)
    assert s.clock.duration_days == 0.01 and s.policies[0].params["alpha"] == 0.5
    # a text that reads as a number or a refused form is quoted when written back
    for text in ("1e3", "08", "0o10", "1:00", "0X1F", "-07", "7E+0"):
        data = {**s.resolved(), "description": text}
        again = tmp_path / "again.yaml"
        again.write_text(dump_yaml(data))
        assert load_scenario(again).description == text


def test_a_merge_key_is_named_as_unsupported(tmp_path):
    f = _text_file(tmp_path, "base: &b {noise_sd: 0.1}\nrewards:\n  <<: *b\n  noise_sd: 0.2\n")
    lines = _problems(f)
    assert f"{f}:5: rewards: a YAML merge key '<<:' is not supported (expected each field " in (
        "\n".join(lines)
    ), lines
    assert not any("!!merge" in ln for ln in lines)


def test_too_many_actors_says_the_count_and_the_limit(tmp_path):
    actors = [{"name": f"A{i}", "kind": "crew"} for i in range(1002)]
    f = _write(tmp_path, {"name": "many", "actors": actors})
    lines = _problems(f)
    assert f"{f}:2: actors: got 1,002 items (expected at most 1,000 item(s))" in lines, lines
