"""Bad input: every broken scenario of the corpus gives its exact message, at once,
with exit code 2 and no traceback; YAML is loaded safely; validate and schema work."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mission.cli import main
from mission.config import ROW_SUM_TOLERANCE, ScenarioError, load_scenario

CORPUS = Path(__file__).parent / "bad_scenarios"
EXPECTED: dict[str, list[str]] = yaml.safe_load((CORPUS / "expected.yaml").read_text())
CASES = sorted(EXPECTED)
REPO = Path(__file__).resolve().parents[1]


def _cli(*args: str, cwd: Path = CORPUS) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "60"}  # a narrow terminal must not wrap messages
    return subprocess.run(
        [sys.executable, "-m", "mission.cli", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )


def test_corpus_and_expectations_match():
    files = {p.name for p in CORPUS.glob("*.yaml")} - {"expected.yaml"}
    assert files == set(EXPECTED), "every corpus file needs expected messages, and vice versa"


@pytest.mark.parametrize("case", CASES)
def test_load_reports_expected_problems(case: str, monkeypatch):
    monkeypatch.chdir(CORPUS)  # messages name the file as given
    with pytest.raises(ScenarioError) as info:
        load_scenario(case)
    text = str(info.value)
    for expected in EXPECTED[case]:
        assert expected in text
    for problem in info.value.problems:
        assert problem.file == case
        # FILE:LINE: ... wherever the file has lines to point at
        if case not in ("empty.yaml",):
            assert problem.line is not None, str(problem)
        assert "(" in problem.message and ")" in problem.message, f"no 'expected' part: {problem}"


@pytest.mark.parametrize("case", CASES)
def test_cli_validate_each_file_exit_2(case: str, capsys, monkeypatch):
    monkeypatch.chdir(CORPUS)
    assert main(["validate", case]) == 2
    captured = capsys.readouterr()
    lines = captured.err.splitlines()
    for expected in EXPECTED[case]:
        assert any(expected in line for line in lines), (expected, captured.err)
    assert captured.out == ""


@pytest.mark.slow
def test_cli_subprocess_on_whole_corpus_no_traceback():
    """The real command, in a fresh process (one for the corpus, to keep it fast):
    every file's messages, exit 2, no traceback, nothing on stdout."""
    proc = _cli("validate", *CASES)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert proc.stdout == ""
    lines = proc.stderr.splitlines()
    for case in CASES:
        for expected in EXPECTED[case]:
            assert any(expected in line for line in lines), (case, expected)
    # and no line that is not a FILE[:LINE]: message of a corpus file
    assert all(line.split(":", 1)[0] in EXPECTED for line in lines), lines


@pytest.mark.slow
def test_cli_subprocess_one_file_per_process():
    """A few single-file invocations, as a user types them."""
    for case in ("python_tag.yaml", "yaml_syntax.yaml", "unknown_policy.yaml"):
        proc = _cli("validate", case)
        assert proc.returncode == 2 and "Traceback" not in proc.stderr
        assert all(e in proc.stderr for e in EXPECTED[case])


@pytest.mark.slow
def test_run_command_rejects_bad_file_before_any_run(tmp_path):
    out = tmp_path / "out"
    proc = _cli("many_errors.yaml", "--out", str(out))
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 4  # all four problems at once
    assert not out.exists(), "nothing may be written for a bad scenario"


@pytest.mark.slow
def test_missing_file_and_folder(tmp_path):
    proc = _cli("validate", str(tmp_path / "nope.yaml"))
    assert proc.returncode == 2
    assert f"{tmp_path / 'nope.yaml'}: no such file (expected a scenario YAML file)" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = _cli("validate", str(tmp_path))
    assert proc.returncode == 2
    assert "is a folder (expected a scenario YAML file)" in proc.stderr


def test_python_tags_construct_nothing(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "evil.yaml"
    bad.write_text(
        "name: evil\nactors: {crew: 1}\n"
        f"description: !!python/object/apply:os.system ['touch {marker}']\n"
        "seed: !!python/name:os.getcwd\n"
    )
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    assert not marker.exists()
    text = str(info.value)
    assert (
        f"{bad}:3: description: YAML tag '!!python/object/apply:os.system' is not allowed" in text
    )
    assert f"{bad}:4: seed: YAML tag '!!python/name:os.getcwd' is not allowed" in text


def test_comment_only_file_is_empty(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("# nothing here\n\n")
    with pytest.raises(ScenarioError, match="file is empty"):
        load_scenario(f)


def test_row_tolerance_is_the_documented_one(tmp_path):
    """Just inside the tolerance passes; just outside fails and says the tolerance."""

    def scenario(habitat_stay: float) -> Path:
        f = tmp_path / "t.yaml"
        f.write_text(
            "name: t\nactors: {crew: 1}\ncrew:\n  transitions:\n"
            "    sleeping: {sleeping: 0.99, habitat: 0.01, eva: 0.0}\n"
            f"    habitat: {{sleeping: 0.01, habitat: {habitat_stay!r}, eva: 0.01}}\n"
            "    eva: {sleeping: 0.0, habitat: 0.03, eva: 0.97}\n"
        )
        return f

    load_scenario(scenario(0.98 + ROW_SUM_TOLERANCE / 2))
    with pytest.raises(ScenarioError) as info:
        load_scenario(scenario(0.98 + ROW_SUM_TOLERANCE * 3))
    assert f"within tolerance {ROW_SUM_TOLERANCE:g}" in str(info.value)
    assert ":6: crew.transitions.habitat: row 'habitat' sums to" in str(info.value)


def test_policy_value_rejected_by_constructor_is_reported(tmp_path, monkeypatch):
    import policies.base as base
    from policies import registry

    class NeedsK(base.BaseSelector):
        def __init__(self, k: int):
            if k <= 0:
                raise ValueError(f"k must be positive, got {k}")
            self.k = k

    registry.names()  # load the built-ins first, then add ours for this test only
    monkeypatch.setitem(registry._BUILTIN, "needs_k_for_test", NeedsK)

    f = tmp_path / "p.yaml"
    f.write_text("name: p\nactors: {crew: 1}\npolicies:\n  - name: needs_k_for_test\n")
    with pytest.raises(
        ScenarioError,
        match=r"p.yaml:4: policies\[0\]: policy 'needs_k_for_test' needs parameter 'k'",
    ):
        load_scenario(f)
    f.write_text("name: p\nactors: {crew: 1}\npolicies:\n  - name: needs_k_for_test\n    k: -1\n")
    with pytest.raises(ScenarioError, match="rejected its parameters: k must be positive, got -1"):
        load_scenario(f)


@pytest.mark.slow
def test_cli_override_errors_are_reported(tmp_path):
    good = REPO / "scenarios" / "mars_sol.yaml"
    proc = _cli(str(good), "--runs", "-1", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2
    assert "runs: got -1 (expected a whole number >= 1 and <= 1000000)" in proc.stderr
    assert "Traceback" not in proc.stderr
    proc = _cli(str(good), "--jobs", "0", "--out", str(tmp_path / "o"))
    assert proc.returncode == 2 and "--jobs: got 0" in proc.stderr


def test_validate_ok_and_schema(capsys):
    good = REPO / "scenarios" / "mars_sol.yaml"
    assert main(["validate", str(good)]) == 0
    assert "ok (4 actors, 3 subtask types, 5 policies, 100 runs)" in capsys.readouterr().out
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["type"] == "object"
    assert {"name", "actors"} <= set(schema["required"])
    assert schema["additionalProperties"] is False
    # the {crew: .., ground: ..} shorthand is in the schema, so editors accept it
    shapes = json.dumps(schema["properties"]["actors"])
    assert '"crew"' in shapes and '"ground"' in shapes


def test_schema_accepts_shipped_scenario():
    jsonschema = pytest.importorskip("jsonschema")
    from mission.config import json_schema

    data = yaml.safe_load((REPO / "scenarios" / "mars_sol.yaml").read_text())
    jsonschema.validate(data, json_schema())
