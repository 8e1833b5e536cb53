"""One study never destroys another, and every way a study stops ends in a message
and a documented exit code: the folder lock, a rerun without --resume, the resume
hint run verbatim, SIGINT with --jobs 1, SIGTERM, unusable --out, every run failing."""

from __future__ import annotations

import contextlib
import os
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

from ledger.contract import LOCK_FILE as LOCK
from ledger.contract import PARTS_DIR as PARTS
from mission.cli import main
from mission.config import load_scenario
from mission.study import StudyError, finished_runs, lock_folder, run_study
from policies import registry
from policies.base import BaseSelector, Decision
from tests.study_processes import group_gone, wait_for_parts

REPO = Path(__file__).resolve().parents[1]
SCENARIO = {
    "name": "folder_guard",
    # runs are stepped in blocks, each block's parts committed together: long runs
    # (about 0.04 s each here) keep a block in progress while a signal is sent
    "clock": {"duration_days": 4.0},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["random", "informed_static", "linucb_hybrid"],
    "runs": 64,
    "seed": 3,
}
QUICK = {**SCENARIO, "clock": {"duration_days": 0.05}, "runs": 3}


def _write(folder: Path, data: dict = SCENARIO) -> Path:
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "mission.cli", *args]


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(REPO)}


def _start(*args: str) -> subprocess.Popen:
    return subprocess.Popen(
        _cmd(*args),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_env(),
        start_new_session=True,  # its own process group, as a terminal's foreground job
    )


def _cli(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run(_cmd(*args), capture_output=True, text=True, env=_env(), timeout=timeout)


def _parts(out: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted((out / PARTS).glob("run-*.csv"))}


@pytest.mark.slow
def test_a_second_process_is_refused_while_a_study_holds_its_folder(tmp_path):
    # long enough (several seconds) for three other commands to try the folder meanwhile
    path = _write(tmp_path, {**SCENARIO, "runs": 160})
    out = tmp_path / "out"
    first = _start(str(path), "--out", str(out), "--jobs", "1", "--no-figures")
    deadline = time.monotonic() + 60
    while not (out / "study.json").exists():
        assert first.poll() is None and time.monotonic() < deadline, first.communicate()
        time.sleep(0.02)
    # the same command, another seed with --force, and analyze, all at once: each is
    # refused at once, naming the holder
    others = [
        [str(path), "--out", str(out), "--jobs", "1", "--no-figures"],
        [str(path), "--out", str(out), "--seed", "9", "--force", "--no-figures"],
        ["analyze", str(out), "--no-figures"],
    ]
    procs = [_start(*args) for args in others]
    results = [(proc.communicate(timeout=60), proc.returncode) for proc in procs]
    assert first.poll() is None, "the first study ended before the others tried its folder"
    for args, ((_, stderr), code) in zip(others, results, strict=True):
        assert code == 2, (args, stderr)
        assert f"in use by another mission-sim process (PID {first.pid})" in stderr, stderr
        assert "Traceback" not in stderr
    # and the first study, untouched, completes its own ledger
    _, stderr = first.communicate(timeout=120)
    assert first.returncode == 0, stderr
    runs = pd.read_csv(out / "ledger.csv", usecols=["run"])["run"]
    assert sorted(runs.unique()) == list(range(160))
    assert yaml.safe_load((out / "scenario.resolved.yaml").read_text())["seed"] == 3


@pytest.mark.slow
def test_the_lock_is_reentrant_in_one_process_and_refuses_another(tmp_path):
    out = tmp_path / "out"
    outer = lock_folder(out)
    inner = lock_folder(out)  # run_study inside the command takes it again
    assert (out / LOCK).read_text().strip() == str(os.getpid())
    inner.release()
    probe = [sys.executable, "-c", "import sys; from mission.study import lock_folder;"
             "from pathlib import Path; lock_folder(Path(sys.argv[1]))", str(out)]  # fmt: skip
    held = subprocess.run(probe, capture_output=True, text=True, env=_env(), timeout=60)
    assert held.returncode != 0 and f"(PID {os.getpid()})" in held.stderr
    outer.release()
    free = subprocess.run(probe, capture_output=True, text=True, env=_env(), timeout=60)
    assert free.returncode == 0, free.stderr


@pytest.mark.slow
def test_the_same_study_again_without_resume_is_refused_and_keeps_its_runs(tmp_path, capsys):
    path = _write(tmp_path, QUICK)
    out = tmp_path / "out"
    scenario = load_scenario(path)

    def stop_after_two(done: int, total: int) -> None:
        if done == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(scenario, out, jobs=1, on_progress=stop_after_two)
    kept = _parts(out)
    assert len(kept) == 2
    args = [str(path), "--out", str(out), "--jobs", "1", "--no-figures"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "already holds 2 of 3 run(s) of this study; nothing was deleted" in err
    assert "--resume" in err and "--force" in err
    assert _parts(out) == kept
    assert main(["resume", str(out), "--jobs", "1", "--no-figures"]) == 0
    ledger = (out / "ledger.csv").read_bytes()
    capsys.readouterr()
    # a finished study is not silently rerun either; --force does
    assert main(args) == 2
    assert "already holds all 3 run(s) of this study" in capsys.readouterr().err
    assert (out / "ledger.csv").read_bytes() == ledger
    assert main([*args, "--force"]) == 0
    assert (out / "ledger.csv").read_bytes() == ledger  # same study, same rows


@pytest.mark.slow
def test_ctrl_c_with_one_job_then_the_printed_hint_run_verbatim_completes_the_study(tmp_path):
    path = _write(tmp_path)
    out = tmp_path / "out"
    # overrides the hint used to drop: the folder must remember them
    proc = _start(str(path), "--out", str(out), "--jobs", "1", "--runs", "48", "--seed", "5")
    wait_for_parts(out, proc, 2)
    os.killpg(proc.pid, signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert "interrupted: " in stderr and " of 48 run(s) finished and kept in" in stderr
    hint = stderr.split("continue with: ", 1)[1].strip()
    argv = shlex.split(hint)
    assert argv[0] == "mission-sim"
    done = _cli(*argv[1:], "--no-figures")
    assert done.returncode == 0, done.stderr
    reference = tmp_path / "reference"
    report = run_study(load_scenario(path, {"runs": 48, "seed": 5}), reference, jobs=2)
    assert report.ok
    assert (out / "ledger.csv").read_bytes() == (reference / "ledger.csv").read_bytes()


@pytest.mark.slow
def test_sigterm_stops_the_workers_and_keeps_the_finished_runs(tmp_path):
    path = _write(tmp_path)
    out = tmp_path / "out"
    proc = _start(str(path), "--out", str(out), "--jobs", "2", "--no-figures")
    wait_for_parts(out, proc, 1)
    os.kill(proc.pid, signal.SIGTERM)  # the parent alone, as a batch system may do
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert "Traceback" not in stderr, stderr
    assert "terminated (SIGTERM): " in stderr and "continue with: mission-sim --resume" in stderr
    assert group_gone(proc.pid), "worker processes outlived the terminated study"
    assert 1 <= finished_runs(load_scenario(path), out) < SCENARIO["runs"]
    assert not (out / "ledger.csv").exists()


def test_a_dangling_symlink_as_out_is_refused_with_a_message(tmp_path, capsys):
    path = _write(tmp_path, QUICK)
    link = tmp_path / "results"
    link.symlink_to(tmp_path / "gone")
    assert main([str(path), "--out", str(link), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{link}: is a symbolic link to {tmp_path / 'gone'}, which does not exist" in err
    assert not (tmp_path / "gone").exists()


def _read_only_parent(tmp_path: Path) -> Path:
    if os.geteuid() != 0:
        parent = tmp_path / "ro"
        parent.mkdir()
        parent.chmod(0o555)
        return parent
    # root writes through permission bits: a read-only file system is what refuses it
    probe = Path("/sys/mission-sim-probe")
    try:
        probe.mkdir()
    except OSError:
        return Path("/sys")
    probe.rmdir()
    pytest.skip("no read-only folder available to root here")


def test_an_unwritable_out_is_refused_with_a_message(tmp_path, capsys):
    path = _write(tmp_path, QUICK)
    out = _read_only_parent(tmp_path) / "mission-sim-out"
    assert main([str(path), "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{out}: cannot create the output folder: " in err
    assert "expected a folder you can write to" in err


def test_resume_of_a_folder_without_a_study_says_so(tmp_path, capsys):
    assert main(["resume", str(tmp_path / "nothing")]) == 2
    assert "no scenario.resolved.yaml here" in capsys.readouterr().err
    assert main(["--resume"]) == 2
    assert "a scenario file is needed" in capsys.readouterr().err


class AlwaysFails(BaseSelector):
    """Fails every run the same way, as a policy with a mistake in it would."""

    def bind(self, setting, rng: np.random.Generator) -> None:
        raise RuntimeError("this policy is broken")

    def select(self, request) -> Decision:  # pragma: no cover - never reached
        return Decision(0, 1.0)


def test_every_run_failing_the_same_way_says_the_error_once(tmp_path, capsys, monkeypatch):
    registry.names()
    monkeypatch.setitem(registry._BUILTIN, "_always_fails_for_test", AlwaysFails)
    data = {**QUICK, "policies": ["random", "_always_fails_for_test"]}
    out = tmp_path / "out"
    assert main([str(_write(tmp_path, data)), "--out", str(out), "--jobs", "1"]) == 1
    err = capsys.readouterr().err
    assert err.count("this policy is broken") == 1, err
    assert "3 runs failed (0, 1, 2): RuntimeError: this policy is broken" in err
    assert "every run failed with the same error" in err
    assert "--resume" not in err and "Traceback" not in err
    assert (out / "failed_runs.csv").read_text().count("this policy is broken") == 3
    assert not (out / "ledger.csv").exists()


@pytest.mark.slow
def test_a_parent_killed_alone_leaves_no_worker_behind_and_its_folder_resumes(tmp_path):
    path = _write(tmp_path)
    out = tmp_path / "out"
    proc = _start(str(path), "--out", str(out), "--jobs", "2", "--no-figures")
    wait_for_parts(out, proc, 1)
    os.kill(proc.pid, signal.SIGKILL)  # the parent only: no clean-up of its own runs
    proc.communicate(timeout=30)
    try:
        # the workers die with it (they would otherwise hold the folder's lock and
        # keep writing parts into it)
        assert group_gone(proc.pid), "worker processes outlived their killed parent"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
    done = _cli("--resume", "--out", str(out), "--jobs", "2", "--no-figures")
    assert done.returncode == 0, done.stderr
    assert "resumed)" in done.stdout


@pytest.mark.slow
def test_force_never_deletes_a_subfolder_another_process_holds(tmp_path):
    """A study in ``OUT/cell`` (as a sweep's cell) is not deleted by ``--force`` on ``OUT``."""
    first = _write(tmp_path, {**QUICK, "name": "first"})
    out = tmp_path / "out"
    assert main([str(first), "--out", str(out), "--jobs", "1", "--no-figures"]) == 0
    cell = out / "cell"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from mission.study import lock_folder;"
         "lock_folder(sys.argv[1], study=False); print('held', flush=True); time.sleep(60)",
         str(cell)],
        stdout=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    try:
        assert holder.stdout.readline() == "held\n"
        other = load_scenario(_write(tmp_path, {**QUICK, "name": "other", "seed": 8}))
        with pytest.raises(StudyError, match=rf"in use by another .* \(PID {holder.pid}\)"):
            run_study(other, out, jobs=1, force=True)
        assert (cell / LOCK).exists() and (out / "ledger.csv").exists()
    finally:
        holder.kill()
        holder.wait()
    assert run_study(other, out, jobs=1, force=True).ok  # once it is free
    assert not cell.exists()


@pytest.mark.slow
def test_a_folder_inside_one_another_process_holds_is_refused(tmp_path, capsys):
    """``analyze`` (or a study) on a cell of a sweep that is still running is refused."""
    out = tmp_path / "sweep"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from mission.study import lock_folder;"
         "lock_folder(sys.argv[1]); print('held', flush=True); time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    try:
        assert holder.stdout.readline() == "held\n"
        (out / "study.json").write_text("{}")  # a study's folder (a sweep's)
        (out / "cell").mkdir()
        assert main(["analyze", str(out / "cell"), "--no-figures"]) == 2
        err = capsys.readouterr().err
        assert f"is inside {out}, which another mission-sim process (PID {holder.pid})" in err
        assert not (out / "cell" / LOCK).exists()
    finally:
        holder.kill()
        holder.wait()


def test_sigterm_during_analyze_says_so_and_frees_the_folder(tmp_path, capsys, monkeypatch):
    from mission import cli
    from mission.study import Terminated

    def terminated(*args, **kwargs):
        raise Terminated

    monkeypatch.setattr(cli.analyze, "analyze_folder", terminated)
    (tmp_path / "ledger.csv").write_text("")  # a result folder (analyze refuses others first)
    assert main(["analyze", str(tmp_path), "--no-figures"]) == 143
    err = capsys.readouterr().err
    assert "terminated (SIGTERM) during the analysis; the ledgers are untouched" in err
    assert f"run it again with: mission-sim analyze {tmp_path}" in err
    lock_folder(tmp_path, study=False).release()  # released on the way out


@pytest.mark.slow
def test_a_sweep_is_refused_a_folder_another_process_holds(tmp_path):
    out = tmp_path / "sweep"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from mission.study import lock_folder;"
         "lock_folder(sys.argv[1]); print('held', flush=True); time.sleep(60)", str(out)],
        stdout=subprocess.PIPE, text=True, env=_env(),
    )  # fmt: skip
    sweep = {**QUICK, "name": "sweep", "sweep": {"grid": {"subtasks": [2, 3]}}}
    try:
        assert holder.stdout.readline() == "held\n"
        with pytest.raises(StudyError, match=rf"in use by another .* \(PID {holder.pid}\)"):
            run_study(load_scenario(_write(tmp_path, sweep)), out, jobs=1, force=True)
        assert [p.name for p in out.iterdir()] == [LOCK]  # no cell folder was made
    finally:
        holder.kill()
        holder.wait()
