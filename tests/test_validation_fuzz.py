"""Property and fuzz tests of validate against real ledgers.

* Any name the validator accepts comes back unchanged from a real ledger read with
  plain ``pandas.read_csv`` (no options); any name it refuses is refused with
  ``FILE:LINE``.
* Scenarios with hostile names and numbers are either refused by ``load_scenario``
  with every problem as ``FILE:LINE: ...`` (never another exception), or run to a
  ledger that ``read_csv`` loads with the documented columns and shape.

Budgets are fixed (``derandomize``): the same examples on every machine.
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path

import pandas as pd
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from ledger.contract import BASE_COLUMNS
from mission.config import (
    NAME_MAX,
    NAME_PATTERN,
    REWARD_ACTOR_FEATURES,
    SHARED_FEATURES,
    ScenarioError,
    check_name,
    dump_yaml,
    load_scenario,
)
from mission.study import run_study
from tests.test_validation_hostile import HOSTILE_NAMES

COLUMNS = [
    *BASE_COLUMNS,
    *(f"z_{f}" for f in SHARED_FEATURES),
    *(f"x_{f}" for f in REWARD_ACTOR_FEATURES),
]

# Names: valid by construction, near misses, and free text over the characters
# that break CSV files, shells and pandas.
_TRAPS = ",\"'\n\r\t \x00\x07\x1b/\\.:;#=é日\u200b\ufeff-_"
hostile_names = st.one_of(
    st.sampled_from(HOSTILE_NAMES),
    st.text(alphabet=st.sampled_from("aZ09" + _TRAPS), min_size=0, max_size=8),
    st.sampled_from(["na", "nan", "null", "none", "true", "inf"]).map(str.upper),
    st.integers(NAME_MAX - 1, NAME_MAX + 1).map(lambda n: "q" * n),
)
safe_names = st.from_regex(NAME_PATTERN, fullmatch=True)


_FUZZ = settings(
    max_examples=40,
    deadline=None,
    derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


def _accepted(name: str) -> bool:
    try:
        check_name(name)
    except ValueError:
        return False
    return True


def _write(folder: Path, data: dict) -> Path:
    path = folder / "fuzz.yaml"
    path.write_text(dump_yaml(data, default_flow_style=False, allow_unicode=True), encoding="utf-8")
    return path


def _assert_file_line(path: Path, exc: ScenarioError) -> None:
    assert exc.problems
    for line in str(exc).splitlines():
        assert re.match(rf"^{re.escape(str(path))}:\d+: \S", line), line


def _run(path: Path, folder: Path) -> pd.DataFrame:
    scenario = load_scenario(path)
    run_study(scenario, folder / "out", jobs=1)
    return pd.read_csv(folder / "out" / "ledger.csv")


def _tiny(**fields) -> dict:
    data = {
        "name": "fuzz",
        "actors": {"crew": ["Hab-1"], "ground": ["Earth-1"]},
        "subtasks": ["navigate"],
        "clock": {"duration_days": 0.02},
        "policies": ["random"],
        "runs": 1,
        "seed": 3,
    }
    data.update(fields)
    return data


FIELDS = ("actor", "subtask", "robot", "label", "scenario")


@st.composite
def five_names(draw) -> dict[str, str]:
    # at most one hostile name: an example refused for one name says nothing of the
    # others, and most examples run to a ledger
    hostile = draw(st.sampled_from([None, None, None, *FIELDS]))
    return {f: draw(hostile_names if f == hostile else safe_names) for f in FIELDS}


@pytest.mark.slow
@_FUZZ
@given(chosen=five_names())
def test_accepted_names_round_trip_through_a_real_ledger(chosen):
    actor, subtask, robot, label, scenario = (chosen[f] for f in FIELDS)
    data = _tiny(
        name=scenario,
        actors={"crew": [actor], "ground": ["Earth-1"]},
        subtasks=[subtask],
        failures={"robots": [robot]},
        policies=[{"name": "random", "label": label}],
    )
    # the validator's verdict is the name rule's, whatever the field
    ok = all(_accepted(n) for n in (actor, subtask, robot, label, scenario)) and actor != "Earth-1"
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _write(folder, data)
        if not ok:
            try:
                load_scenario(path)
            except ScenarioError as exc:
                _assert_file_line(path, exc)
                event("refused")
                return
            raise AssertionError(f"accepted a refused name: {data}")
        ledger = _run(path, folder)
    event("ran")
    assert len(ledger) > 0
    assert set(ledger["actor"]) <= {actor, "Earth-1"}
    assert set(ledger["oracle_actor"]) <= {actor, "Earth-1"}
    assert set(ledger["subtask"]) == {subtask}
    assert set(ledger["robot"]) == {robot}
    assert set(ledger["policy"]) == {label}
    assert list(ledger.columns) == COLUMNS


# Hostile numbers: non-finite, huge, negative, of the wrong type, and a few valid
# small values (kept small so an accepted scenario runs in a fraction of a second).
_INF, _NAN = float("inf"), float("nan")
HOSTILE = {
    ("clock", "duration_days"): [_INF, _NAN, -1.0, 0.0, 1e308, 1e6, 0.01, 0.02],
    ("clock", "tick_minutes"): [_INF, _NAN, 0.0, -5.0, 1e-300, 0.05, 5.0, 10.0],
    ("clock", "hours_per_day"): [_INF, 1e308, 0.0, 24.66, 12.0],
    ("rewards", "noise_sd"): [_INF, _NAN, -0.1, 1e300, 0.0, 0.5],
    ("rewards", "population_seed"): [-1, 2**64, 0, 7],
    ("humans", "meal_mean_hours"): [0.0, 1e-300, _INF, 3.0],
    ("failures", "every_ticks"): [0, -1, 2.5, 10**30, 1, 2],
    (None, "runs"): [0, -1, 10**12, 1.5, "many", 1, 2],
    (None, "seed"): [-1, 2**64, "abc", 0, 2**63 - 1],
}
POLICY_PARAMS = {
    "linucb_hybrid": {"alpha": ["high", _NAN, _INF, -1.0, 0.0, 1e300, 0.5, 2.0]},
    "klempucb": {
        "c": [_NAN, _INF, -1.0, 5.0],
        "reward_max": [_INF, 0.0, 2.5],
        "bins": [0, 2.5, 10],
    },
    "lints": {"v": [_NAN, -1.0, 0.5]},
}


MUTATIONS = [
    *((block, key, v) for (block, key), values in HOSTILE.items() for v in values),
    *(
        ("policy", (name, key), v)
        for name, ps in POLICY_PARAMS.items()
        for key, vs in ps.items()
        for v in vs
    ),
    *(("name", field, None) for field in ("label", "actor", "subtask")),
]


@st.composite
def hostile_scenarios(draw) -> dict:
    data = _tiny()
    policies: list = ["random"]
    for block, key, value in draw(st.lists(st.sampled_from(MUTATIONS), max_size=3)):
        if block is None:
            data[key] = value
        elif block == "policy":
            name, param = key
            policies.append({"name": name, "label": f"p{len(policies)}", param: value})
        elif block == "name":
            name = draw(st.one_of(safe_names, hostile_names))
            if key == "label":
                policies[0] = {"name": "random", "label": name}
            elif key == "actor":
                data["actors"] = {"crew": [name], "ground": ["Earth-1"]}
            else:
                data["subtasks"] = [name]
        else:
            data.setdefault(block, {})[key] = value
    data["policies"] = policies
    return data


@pytest.mark.slow
@_FUZZ
@given(data=hostile_scenarios())
def test_hostile_scenarios_refused_with_file_line_or_run_to_a_readable_ledger(data):
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        path = _write(folder, data)
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            _assert_file_line(path, exc)
            event("refused")
            return
        event("ran")
        run_study(scenario, folder / "out", jobs=1)
        ledger = pd.read_csv(folder / "out" / "ledger.csv")
    assert list(ledger.columns) == COLUMNS
    labels = list(scenario.policy_labels)
    assert sorted(set(ledger["policy"])) == sorted(labels)
    groups = ledger.groupby(["run", "policy"])["event"]
    assert groups.ngroups == scenario.runs * len(labels)
    # every run and policy has the same events 0..E-1, in order
    events = groups.apply(list)
    first = events.iloc[0]
    assert first == list(range(len(first)))
    assert all(e == first for e in events) or scenario.failures.mode == "tasks"
    assert len(ledger) == len(first) * len(labels) * scenario.runs
    assert ledger[["reward", "regret", "cum_regret", "probability"]].notna().all().all()


# Number forms as a user types them: every non-decimal form (leading zero, 0x, 0o,
# 0b, colon), quoted numbers and whole numbers with a point are refused at their
# line with the decimal number to write; decimal forms are read as the number written.
_DIGITS = st.integers(0, 400)
number_texts = st.one_of(
    _DIGITS.map(lambda n: f"0{n}"),
    _DIGITS.map(lambda n: f"0x{n:x}"),
    _DIGITS.map(lambda n: f"0o{n:o}"),
    _DIGITS.map(lambda n: f"0b{n:b}"),
    st.tuples(st.integers(1, 9), st.integers(0, 59)).map(lambda t: f"{t[0]}:{t[1]:02d}"),
    _DIGITS.map(lambda n: f'"{n + 1}"'),
    _DIGITS.map(lambda n: f"{n + 1}.0"),
    _DIGITS.map(lambda n: f"{n + 1}e0"),
    _DIGITS.map(lambda n: str(n + 1)),
)
NUMBER_FIELDS = [(None, "seed"), (None, "runs"), ("failures", "every_ticks")]


def _meant(text: str) -> int | None:
    """The whole number a text means when written in decimal, or None if refused."""
    if text.startswith(('"', "0")) and text != "0" or ":" in text or "." in text or "e" in text:
        return None
    return int(text)


@_FUZZ
@given(text=number_texts, field=st.sampled_from(NUMBER_FIELDS))
def test_number_forms_are_read_as_written_or_refused_with_the_number_meant(text, field):
    block, key = field
    line = f"{block}:\n  {key}: {text}\n" if block else f"{key}: {text}\n"
    body = "name: numbers\nactors: {crew: 1, ground: 1}\nclock: {duration_days: 0.02}\n"
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "numbers.yaml"
        path.write_text(body + line)
        meant = _meant(text)
        try:
            scenario = load_scenario(path)
        except ScenarioError as exc:
            _assert_file_line(path, exc)
            assert meant is None or meant > 10**6, (text, str(exc))
            (problem,) = exc.problems
            assert problem.line == (5 if block else 4), str(exc)
            assert "write " in problem.message or meant is not None, str(exc)
            event("refused")
            return
    assert meant is not None, f"{text} accepted"
    value = getattr(getattr(scenario, block), key) if block else getattr(scenario, key)
    assert value == meant
    event("read")


# Symbolic links planted in a result folder: whichever entry (or a new folder the
# tool would create) is a link, and whether to a file or a folder, every command that
# writes the folder refuses it with a message naming the link, and the link's
# target is left exactly as it was.
_LINKED_RESULT: dict[str, Path] = {}


def _linked_result() -> Path:
    if "folder" not in _LINKED_RESULT:
        root = Path(tempfile.mkdtemp(prefix="links-"))
        path = _write(root, _tiny(runs=2))
        from mission.cli import main

        assert main([str(path), "--out", str(root / "out"), "--jobs", "1", "--no-figures"]) == 0
        _LINKED_RESULT["folder"] = root / "out"
        _LINKED_RESULT["scenario"] = path
    return _LINKED_RESULT["folder"]


def _entries(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


@pytest.mark.slow
@settings(max_examples=12, deadline=None, derandomize=True)
@given(
    pick=st.integers(0, 10**6),
    extra=st.sampled_from([None, "figures", "parts", "figures/sub"]),
    to_folder=st.booleans(),
    command=st.sampled_from(["analyze", "run", "evaluate"]),
)
def test_a_link_anywhere_in_a_result_folder_is_refused_and_its_target_kept(
    pick, extra, to_folder, command
):
    import shutil

    from mission.cli import main

    source = _linked_result()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp) / "copy"
        shutil.copytree(source, folder, symlinks=True)
        entries = _entries(folder)
        name = extra or entries[pick % len(entries)]
        link = folder / name
        if link.is_dir() and not link.is_symlink():
            shutil.rmtree(link)
        elif link.exists():
            link.unlink()
        link.parent.mkdir(parents=True, exist_ok=True)
        bait = Path(tmp) / "bait"
        if to_folder:
            bait.mkdir()
        else:
            bait.write_text("precious\n")
        link.symlink_to(bait, target_is_directory=to_folder)
        argv = {
            "analyze": ["analyze", str(folder)],
            "run": [str(_LINKED_RESULT["scenario"]), "--out", str(folder), "--force"],
            "evaluate": ["evaluate", str(folder), "--policy", "random"],
        }[command]
        import contextlib
        import io

        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            code = main(argv)
        assert code == 2, err.getvalue()
        assert f"{link}: is a symbolic link (to {bait})" in err.getvalue()
        assert "Traceback" not in err.getvalue()
        assert link.is_symlink()
        if to_folder:
            assert list(bait.iterdir()) == []
        else:
            assert bait.read_text() == "precious\n"
    event(f"{command}: {name.split('/')[0]}")
