"""A worker process that dies on one run: reported with that run, retried once, then
listed as failed; every other run's rows are kept exactly."""

from __future__ import annotations

import copy
import os
from pathlib import Path

import numpy as np
import pytest
import yaml

from mission.cli import main
from mission.config import load_scenario
from mission.study import MAX_ATTEMPTS, run_study
from mission.world import policy_stream, run_seed
from policies import registry
from policies.base import BaseSelector, Decision

# every test runs a study whose worker processes die: integration, not unit
pytestmark = pytest.mark.slow

SEED, RUNS, POISONED = 11, 6, 3
POISON_LABEL = "_poison_for_test"  # its stream is keyed by its label


class Poison(BaseSelector):
    """Uniform random choices, except on the one run whose policy stream starts with
    ``die_on``: there it logs its pid to ``log`` and kills its process (``os._exit``)
    or raises. The selector never sees the run index, but its random stream is a
    function of the run's seed, which the test can compute; a copy of the stream is
    probed so the draws the policy makes are unchanged."""

    def __init__(self, die_on: float = -1.0, log: str = "", how: str = "exit"):
        self.die_on = die_on
        self.log = log
        self.how = how

    def bind(self, setting, rng: np.random.Generator) -> None:
        super().bind(setting, rng)
        if copy.deepcopy(rng).random() == self.die_on:
            with open(self.log, "a") as fh:
                fh.write(f"{os.getpid()}\n")
            if self.how == "exit":
                os._exit(1)
            raise RuntimeError("poisoned run")

    def select(self, request) -> Decision:
        n = len(request.available)
        return Decision(int(self.rng.integers(n)), 1.0 / n)


@pytest.fixture(autouse=True)
def poison_registered(monkeypatch):
    registry.names()  # built-ins first; ours only for these tests (workers are forked)
    monkeypatch.setitem(registry._BUILTIN, "_poison_for_test", Poison)


def _first_draw(run: int) -> float:
    return float(policy_stream(run_seed(SEED, run), POISON_LABEL).random())


def _scenario(folder: Path, die_on: float, how: str = "exit") -> Path:
    data = {
        "name": f"poison_{how}",
        "clock": {"duration_days": 0.1},
        "actors": {"crew": 2, "ground": 1},
        "policies": [
            {"name": "random"},
            {"name": "informed_static"},
            {
                "name": "_poison_for_test",
                "die_on": die_on,
                "log": str(folder / "deaths"),
                "how": how,
            },
        ],
        "runs": RUNS,
        "seed": SEED,
    }
    path = folder / f"poison_{how}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def _rows_by_run(ledger: Path) -> tuple[str, dict[int, list[str]]]:
    header, *rows = ledger.read_text().splitlines(keepends=True)
    by_run: dict[int, list[str]] = {}
    for row in rows:
        by_run.setdefault(int(row.split(",", 1)[0]), []).append(row)
    return header, by_run


def test_poison_targets_one_run_only():
    draws = [_first_draw(r) for r in range(RUNS)]
    assert len(set(draws)) == RUNS  # so die_on names exactly one run


def test_dead_worker_is_reported_retried_once_others_kept(tmp_path, capsys):
    # the same study with the poison disarmed is the reference for the kept runs
    clean = tmp_path / "clean"
    clean.mkdir()
    assert run_study(load_scenario(_scenario(clean, -1.0)), clean / "out", jobs=2).ok
    ref_header, ref_rows = _rows_by_run(clean / "out" / "ledger.csv")

    path = _scenario(tmp_path, _first_draw(POISONED))
    out = tmp_path / "out"
    code = main([str(path), "--out", str(out), "--jobs", "2", "--no-figures"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert (
        f"run {POISONED} failed: the worker process running this run died (exit code 1); "
        f"tried {MAX_ATTEMPTS} times"
    ) in err
    assert "1 run(s) failed (listed in failed_runs.csv)" in err
    assert f"a worker process died (exit code 1) while running run {POISONED}" in err
    assert "Traceback" not in err

    # retried exactly once: two processes died, each on the poisoned run
    pids = (tmp_path / "deaths").read_text().split()
    assert len(pids) == MAX_ATTEMPTS and len(set(pids)) == MAX_ATTEMPTS
    assert os.getpid() not in map(int, pids)  # never retried inside the study itself

    failed = (out / "failed_runs.csv").read_text().splitlines()
    assert failed[0] == "run,error" and len(failed) == 2
    assert failed[1].startswith(f"{POISONED},")

    header, rows = _rows_by_run(out / "ledger.csv")
    assert header == ref_header
    assert sorted(rows) == [r for r in range(RUNS) if r != POISONED]
    for run, lines in rows.items():
        assert lines == ref_rows[run], f"run {run} differs from the clean study"


def test_run_study_report_names_the_crashed_run(tmp_path):
    path = _scenario(tmp_path, _first_draw(POISONED))
    report = run_study(load_scenario(path), tmp_path / "out", jobs=2)
    assert not report.ok
    assert [(cell, run) for cell, run, _ in report.failures] == [("", POISONED)]
    # each death recorded against the run it was on (the retry runs alone, so exactly)
    assert [(run, code) for _, run, code in report.crashes if run == POISONED][-1] == (POISONED, 1)
    assert report.runs_done == RUNS - 1


def test_raising_run_is_retried_once_then_reported(tmp_path):
    path = _scenario(tmp_path, _first_draw(1), how="raise")
    report = run_study(load_scenario(path), tmp_path / "out", jobs=2)
    assert [(run, err) for _, run, err in report.failures] == [(1, "RuntimeError: poisoned run")]
    assert len((tmp_path / "deaths").read_text().split()) == MAX_ATTEMPTS
    header, rows = _rows_by_run(tmp_path / "out" / "ledger.csv")
    assert sorted(rows) == [0, 2, 3, 4, 5]
