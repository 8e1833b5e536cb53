"""Policies of one's own from the CLI: --import, entry points, the example plugin,
and the provenance a study records in study.json."""

from __future__ import annotations

import importlib.util
import json
import os
import platform
import subprocess
import sys
from importlib import metadata
from pathlib import Path

import pytest

from mission import provenance
from mission.cli import _plugins_first, main
from policies import registry

REPO = Path(__file__).resolve().parent.parent

PLUGIN = '''
import numpy as np
import policies
from policies import BaseSelector, Decision


@policies.register("{name}")
class LastFree(BaseSelector):
    """The last available actor."""

    def select(self, request):
        return Decision(int(np.flatnonzero(request.available)[-1]), 1.0)
'''

SCENARIO = """
name: plugged
actors: {crew: 2, ground: 1}
clock: {duration_days: 0.2}
policies: [random, NAME]
runs: 2
seed: 3
"""


@pytest.fixture(autouse=True)
def _own_plugin_list(monkeypatch):
    # --import is once a process: keep this file's imports out of other tests' resume
    # hints and work items
    from policies import registry as _registry

    monkeypatch.setattr(_registry, "_PLUGINS", list(_registry._PLUGINS))


def write_plugin(folder: Path, stem: str, name: str) -> Path:
    path = folder / f"{stem}.py"
    path.write_text(PLUGIN.format(name=name))
    return path


def test_import_options_are_taken_out_wherever_they_stand() -> None:
    plugins, rest = _plugins_first(["a.yaml", "--import", "m1", "--runs", "2", "--import=m2.py"])
    assert plugins == ["m1", "m2.py"]
    assert rest == ["a.yaml", "--runs", "2"]


def test_a_py_file_registers_its_policy_and_is_recorded_by_absolute_path(tmp_path: Path) -> None:
    path = write_plugin(tmp_path, "plug_file_a", "test_last_free_a")
    registry.import_plugins([str(path)])
    registry.import_plugins([str(path)])  # once a process
    assert registry.get("test_last_free_a").__name__ == "LastFree"
    assert registry.plugin_modules().count(str(path.resolve())) == 1


def test_a_module_name_is_found_in_the_current_folder(tmp_path: Path, monkeypatch) -> None:
    write_plugin(tmp_path, "plug_module_b", "test_last_free_b")
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", [p for p in sys.path if p not in ("", str(tmp_path))])
    registry.import_plugins(["plug_module_b"])
    assert "test_last_free_b" in registry.names()


@pytest.mark.parametrize(
    ("module", "says"),
    [
        ("no_such_plugin_module", "--import no_such_plugin_module: no such module"),
        ("missing_file.py", "--import missing_file.py: no such file"),
        ("broken_plugin.py", "--import broken_plugin.py: importing it failed: ZeroDivisionError"),
    ],
)
def test_a_bad_import_is_one_line_and_exit_2(module, says, tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "broken_plugin.py").write_text("x = 1 / 0\n")
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "random"))
    assert main(["--import", module, "validate", "s.yaml"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(says) and "\n" not in err and "Traceback" not in err


def test_validate_with_import_and_the_hint_without(tmp_path, monkeypatch, capsys) -> None:
    monkeypatch.chdir(tmp_path)
    write_plugin(tmp_path, "plug_cli_c", "test_last_free_c")
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "test_last_free_d"))
    assert main(["validate", "s.yaml"]) == 2
    assert "mission-sim --import MODULE" in capsys.readouterr().err
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "test_last_free_c"))
    assert main(["validate", "s.yaml", "--import", "plug_cli_c.py"]) == 0


def test_a_broken_entry_point_is_named_with_its_package(monkeypatch) -> None:
    class Broken:
        name, value = "bad_policy", "bad_pkg.mod:Bad"
        dist = type("D", (), {"name": "bad-pkg"})()

        def load(self):
            raise ImportError("No module named 'bad_pkg'")

    monkeypatch.setattr(registry, "_ENTRY_POINTS", None)
    monkeypatch.setattr(registry.metadata, "entry_points", lambda group: [Broken()])
    with pytest.raises(registry.PluginError) as info:
        registry.names()
    message = str(info.value)
    assert "'bad_policy'" in message and "bad-pkg" in message and "No module named" in message


def test_an_entry_point_with_a_built_in_name_is_refused(monkeypatch) -> None:
    # before: the built-in was kept silently, so a study ran another policy than the
    # plugin its user installed
    class Impostor:
        pass

    class Clash:
        name, value = "softmax", "other_pkg:Softmax"
        dist = type("D", (), {"name": "other-pkg"})()

        def load(self):
            return Impostor

    monkeypatch.setattr(registry, "_ENTRY_POINTS", None)
    monkeypatch.setattr(registry.metadata, "entry_points", lambda group: [Clash()])
    with pytest.raises(registry.PluginError) as info:
        registry.get("softmax")
    message = str(info.value)
    assert "'softmax'" in message and "Impostor" in message and "policies.softmax" in message
    assert "rename the entry point" in message


def test_version_option(capsys) -> None:
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"mission-sim {provenance.version()}"


def test_git_commit_outside_a_checkout_is_none(tmp_path: Path) -> None:
    assert provenance.git_commit(tmp_path) is None


@pytest.mark.slow
def test_study_json_records_provenance_of_each_invocation(tmp_path: Path, monkeypatch) -> None:
    from mission import load_scenario, run_study

    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "informed_static"))
    monkeypatch.setattr(sys, "argv", ["mission-sim", "s.yaml", "--runs", "2"])
    scenario = load_scenario(tmp_path / "s.yaml")
    out = tmp_path / "out"
    assert run_study(scenario, out, jobs=1).ok
    assert run_study(scenario, out, jobs=1, resume=True).ok
    data = json.loads((out / "study.json").read_text())
    assert data["fingerprint"] == scenario.fingerprint()  # the manifest is unchanged
    first, second = data["invocations"]
    assert first["mission_sim"] == provenance.version() == metadata.version("mission-sim")
    assert first["python"] == platform.python_version()
    assert first["cpu_count"] == os.cpu_count()
    assert first["command"] == ["mission-sim", "s.yaml", "--runs", "2"]
    assert first["packages"]["numpy"] == metadata.version("numpy")
    assert first["started"] <= first["ended"] <= second["started"] <= second["ended"]
    assert (first["resumed"], second["resumed"]) == (False, True)
    assert first["outcome"] == second["outcome"] == "done"
    if (REPO / ".git").exists():
        head = subprocess.run(
            ["git", "-C", str(REPO), "rev-parse", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        assert first["git"]["commit"] == head


@pytest.mark.slow
def test_a_study_with_an_imported_policy_in_worker_processes(tmp_path: Path) -> None:
    """--import reaches the process pool's workers (and the parent writes it down)."""
    path = write_plugin(tmp_path, "plug_study_e", "last_free_e")
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "last_free_e"))
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    cmd = [sys.executable, "-m", "mission.cli", "--import", str(path), "s.yaml"]
    done = subprocess.run(
        [*cmd, "--out", "out", "--jobs", "2", "--no-figures"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "last_free_e" in (tmp_path / "out" / "summary.csv").read_text()
    record = json.loads((tmp_path / "out" / "study.json").read_text())["invocations"][0]
    assert record["plugins"] == [str(path.resolve())]


@pytest.mark.slow
def test_a_worker_that_does_not_fork_imports_the_plugins_itself(tmp_path: Path) -> None:
    """A Dask worker (like a spawned process) has none of the parent's imports: the
    work item names the plugins and the worker imports them before validating."""
    import concurrent.futures as cf
    import multiprocessing as mp

    from mission import load_scenario
    from mission.study.plan import WorkItem
    from mission.study.worker import execute

    path = write_plugin(tmp_path, "plug_spawn_f", "last_free_f")
    registry.import_plugins([str(path)])
    (tmp_path / "s.yaml").write_text(SCENARIO.replace("NAME", "last_free_f"))
    scenario = load_scenario(tmp_path / "s.yaml")
    item = WorkItem(
        "", (0,), scenario.model_dump(mode="json"), scenario.fingerprint(),
        plugins=(str(path.resolve()),),
    )  # fmt: skip
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        [result] = pool.submit(execute, item).result(timeout=120)
    assert result.error is None, result.error
    assert b"last_free_f" in result.csv  # the part's CSV bytes


def _example_installed() -> bool:
    try:
        return registry.get("mean_softmax").__module__ == "mission_sim_example"
    except registry.UnknownPolicyError:
        return False


@pytest.mark.slow
def test_the_example_plugin_package_runs_in_a_study(tmp_path: Path) -> None:
    """scripts/check installs examples/policy_plugin first; CI must not skip this."""
    if not _example_installed():
        if os.environ.get("CI") == "true":
            pytest.fail("examples/policy_plugin is not installed (scripts/check installs it)")
        pytest.skip("examples/policy_plugin is not installed: pip install ./examples/policy_plugin")
    scenario = REPO / "examples" / "policy_plugin" / "example_study.yaml"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    done = subprocess.run(
        [sys.executable, "-m", "mission.cli", str(scenario), "--out", "out", "--jobs", "2",
         "--no-figures"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    summary = (tmp_path / "out" / "summary.csv").read_text()
    assert "mean_softmax" in summary
    import pandas as pd

    ledger = pd.read_csv(tmp_path / "out" / "ledger.csv")
    soft = ledger[ledger["policy"] == "mean_softmax"]
    assert sorted(soft["run"].unique()) == [0, 1]
    # a softmax over 4 actors: logged probabilities are in (0, 1) and not all 1.0
    assert soft["probability"].between(0, 1, inclusive="right").all()
    assert (soft["probability"] < 1).any()


def test_the_resume_hint_repeats_the_imports(tmp_path: Path, monkeypatch) -> None:
    from mission.cli import resume_hint

    path = write_plugin(tmp_path, "plug_hint_g", "test_last_free_g")
    registry._PLUGINS.clear()
    assert resume_hint(Path("out")) == "mission-sim --resume --out out"
    registry.import_plugins([str(path)])
    assert resume_hint(Path("out")) == f"mission-sim --import {path.resolve()} --resume --out out"


def test_a_module_both_imported_and_an_entry_point_is_one_policy(tmp_path, monkeypatch) -> None:
    # before: the module ran twice (once per name), its two class objects met under one
    # policy name, and every study with that policy failed with "registered twice"
    path = write_plugin(tmp_path, "plug_twice", "test_twice_policy")
    registry.import_plugins([str(path)])  # --import plug_twice.py: module "plug_twice"
    spec = importlib.util.spec_from_file_location("pkg_of_plug.plug_twice", path)
    again = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "pkg_of_plug.plug_twice", again)
    spec.loader.exec_module(again)  # the entry point's import of the same file

    class EntryPoint:
        name, value = "test_twice_policy", "pkg_of_plug.plug_twice:LastFree"
        dist = type("D", (), {"name": "pkg-of-plug"})()

        def load(self):
            return again.LastFree

    monkeypatch.setattr(registry, "_ENTRY_POINTS", None)
    monkeypatch.setattr(registry.metadata, "entry_points", lambda group: [EntryPoint()])
    first = sys.modules["plug_twice"].LastFree
    assert again.LastFree is not first and registry.same_policy(first, again.LastFree)
    assert registry.get("test_twice_policy") is first  # the first registration stays


def test_another_class_under_a_taken_name_is_still_refused(tmp_path) -> None:
    registry.import_plugins([str(write_plugin(tmp_path, "plug_first", "test_taken_name"))])
    other = tmp_path / "plug_other.py"
    other.write_text(PLUGIN.format(name="test_taken_name").replace("LastFree", "Another"))
    with pytest.raises(registry.PluginError) as info:
        registry.import_plugins([str(other)])
    message = str(info.value)
    assert "registered twice" in message
    assert "plug_first.LastFree" in message and "plug_other.Another" in message
