"""A policy's ``prepare_process`` hook (compiled kernels) runs once, in the study's own
process, before its pool forks the workers, which inherit what it loaded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from mission.config import load_scenario
from mission.study import run_study, worker
from policies import registry
from policies.base import BaseSelector, Decision


class Prepared(BaseSelector):
    """Uniform random choices; ``prepare_process`` appends this process's pid to
    ``$PREPARED_LOG`` (the hook takes no arguments: it is per class, not per policy)."""

    @staticmethod
    def prepare_process() -> None:
        with open(os.environ["PREPARED_LOG"], "a") as fh:
            fh.write(f"{os.getpid()}\n")

    def select(self, request) -> Decision:
        n = len(request.available)
        return Decision(int(self.rng.integers(n)), 1.0 / n)


@pytest.fixture
def log(tmp_path, monkeypatch) -> Path:
    registry.names()  # built-ins first; ours only for these tests (workers are forked)
    monkeypatch.setitem(registry._BUILTIN, "_prepared_for_test", Prepared)
    # a scenario prepared by an earlier test in this process is not prepared again
    monkeypatch.setattr(worker, "_PREPARED", {})
    path = tmp_path / "prepared.log"
    monkeypatch.setenv("PREPARED_LOG", str(path))
    return path


def _pids(log: Path) -> list[int]:
    return [int(p) for p in log.read_text().split()] if log.exists() else []


def test_each_named_class_is_prepared_once(log):
    registry.prepare_process(["_prepared_for_test", "random", "_prepared_for_test"])
    assert _pids(log) == [os.getpid()]


def test_unknown_names_are_left_for_validation(log):
    registry.prepare_process(["no_such_policy", "random"])  # no error, nothing run
    assert _pids(log) == []


@pytest.mark.slow
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_study_prepares_in_its_own_process_only(tmp_path, log, jobs):
    data = {
        "name": "prepared",
        "clock": {"duration_days": 0.1},
        "actors": {"crew": 2, "ground": 1},
        "policies": ["random", "_prepared_for_test"],
        "runs": 6,
        "seed": 3,
    }
    path = tmp_path / "prepared.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    report = run_study(load_scenario(path), tmp_path / "out", jobs=jobs)
    assert report.ok
    # several work items over two workers, each of which would have prepared for itself
    assert _pids(log) == [os.getpid()]
