"""Memory known before the run (issue 28 item 3): ``validate`` prints every study's
estimated peak memory per worker and its ledger's size, ``run`` refuses a study that
would not fit before anything is written (``--ignore-memory`` tries anyway), and the
estimate is held to within 25% of the peak a real study reaches."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from mission import memory
from mission.cli import main
from mission.config import load_scenario

LONG = {
    "name": "long_run",
    "clock": {"tick_minutes": 1, "duration_days": 92},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["random"],
    "runs": 1,
    "seed": 1,
}
BLOCK = {
    "name": "block_of_runs",
    "clock": {"tick_minutes": 1, "duration_days": 6},
    "actors": {"crew": 2, "ground": 2},
    "policies": ["random", "linucb_hybrid", "klempucb"],
    "runs": 8,
    "seed": 1,
}
TINY = {
    "name": "tiny",
    "clock": {"duration_days": 0.05},
    "actors": {"crew": 1, "ground": 1},
    "policies": ["random"],
    "runs": 2,
    "seed": 1,
}

# The study alone in a fresh child, so that RUSAGE_CHILDREN's peak is its own and not
# that of another process this test session started earlier.
_MEASURE = """
import resource, subprocess, sys
done = subprocess.run(sys.argv[1:], capture_output=True, text=True)
if done.returncode:
    sys.exit(done.stderr)
print(resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss * 1024)
"""


def _file(folder: Path, data: dict) -> Path:
    path = folder / f"{data['name']}.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def test_validate_prints_the_peak_memory_and_the_ledger_size(tmp_path, capsys):
    path = _file(tmp_path, BLOCK)
    assert main(["validate", str(path)]) == 0
    out = capsys.readouterr().out
    estimate = memory.estimate_memory(load_scenario(path))
    rows = round(6 * 24.66 * 60) * 3 * 8  # 1-minute ticks, one robot, 3 policies, 8 runs
    assert estimate.rows == int(rows)
    assert f"ledger about {memory.size_text(estimate.ledger_bytes)} ({estimate.rows:,} rows)" in out
    assert f"peak memory about {memory.size_text(estimate.worker_bytes)} per worker" in out


def test_run_refuses_a_study_that_does_not_fit_and_writes_nothing(tmp_path, capsys, monkeypatch):
    path = _file(tmp_path, TINY)
    out = tmp_path / "out"
    estimate = memory.estimate_memory(load_scenario(path), 1)
    monkeypatch.setattr(memory, "available_memory", lambda: estimate.total_bytes // 2)
    assert main([str(path), "--out", str(out), "--jobs", "1", "--no-figures"]) == 2
    err = capsys.readouterr().err
    need, have = memory.size_text(estimate.total_bytes), memory.size_text(estimate.total_bytes // 2)
    assert f"the study needs about {need} of memory and {have} is available" in err
    assert f"peak memory about {memory.size_text(estimate.worker_bytes)} per worker" in err
    assert "--ignore-memory" in err and not out.exists()
    # the user may try anyway
    assert (
        main([str(path), "--out", str(out), "--jobs", "1", "--no-figures", "--ignore-memory"]) == 0
    )
    assert (out / "ledger.csv").is_file()


def test_the_refusal_suggests_fewer_jobs_when_one_worker_fits():
    estimate = memory.MemoryEstimate(
        worker_bytes=10**9, workers=4, parent_bytes=10**8, rows=1, ledger_bytes=1
    )
    assert memory.memory_problem(estimate, 5 * 10**9) is None
    assert "--jobs 2," in memory.memory_problem(estimate, 2 * 10**9 + 2 * 10**8)


@pytest.mark.slow
@pytest.mark.parametrize("data", [LONG, BLOCK], ids=["one long run", "a block of runs"])
def test_the_estimate_is_within_a_quarter_of_the_measured_peak(tmp_path, data):
    path = _file(tmp_path, data)
    study = [sys.executable, "-m", "mission.cli", str(path), "--out", str(tmp_path / "out")]
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE, *study, "--jobs", "1", "--no-figures"],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr
    measured = int(done.stdout.split()[-1])
    from ledger.read import DIGEST_COLUMNS

    estimate = memory.estimate_memory(load_scenario(path), 1, DIGEST_COLUMNS)
    ratio = estimate.total_bytes / measured
    print(json.dumps({"estimate": estimate.total_bytes, "measured": measured, "ratio": ratio}))
    assert 0.75 <= ratio <= 1.25, (estimate.total_bytes, measured)


@pytest.mark.parametrize("keep", [(), "digest"])
def test_a_long_run_formatted_in_slices_gives_the_same_bytes_and_kept_columns(keep):
    import numpy as np

    from ledger.csvtext import LedgerFormatter
    from ledger.read import DIGEST_COLUMNS
    from mission.config import Scenario
    from mission.engine.choose import run_engine
    from mission.study.worker import _format_in_slices

    scenario = Scenario.from_dict({**BLOCK, "clock": {"duration_days": 0.5}, "runs": 1})
    result = run_engine(scenario, 0)
    wanted = DIGEST_COLUMNS if keep else ()
    whole = _format_in_slices(LedgerFormatter(), result.columns, result.n_rows, wanted)
    sliced = _format_in_slices(
        LedgerFormatter(), result.columns, result.n_rows, wanted, slice_rows=97
    )
    assert result.n_rows > 3 * 97
    assert sliced[0] == whole[0]
    if not keep:
        assert whole[1] is None and sliced[1] is None
        return
    assert set(sliced[1]) == set(whole[1]) and len(whole[1]) >= 6
    for name, value in whole[1].items():
        got = sliced[1][name]
        if isinstance(value, tuple):
            assert got[1] == value[1], name
            value, got = value[0], got[0]
        assert got.dtype == value.dtype and np.array_equal(got, value, equal_nan=True), name


def test_the_trace_formatted_in_slices_is_the_file_pandas_writes():
    from ledger.contract import FLOAT_FORMAT
    from mission.actors import LOCATIONS
    from mission.config import Scenario
    from mission.engine.choose import run_engine
    from mission.run_frames import trace_frame
    from mission.study.worker import _trace_text

    scenario = Scenario.from_dict({**BLOCK, "clock": {"duration_days": 0.5}, "runs": 1})
    trace = run_engine(scenario, 0).trace
    kinds = tuple(a.kind for a in scenario.actors)
    frame = trace_frame(trace, scenario.actor_names, kinds, LOCATIONS)
    whole = frame.to_csv(index=False, float_format=FLOAT_FORMAT, lineterminator="\n")
    assert len(frame) > 3 * 97
    assert _trace_text(scenario, trace, slice_rows=97) == whole.encode()
    assert _trace_text(scenario, trace) == whole.encode()


@pytest.mark.parametrize("keep", [(), "digest"])
def test_a_long_run_written_a_slice_at_a_time_is_the_part_of_its_whole_text(
    tmp_path, monkeypatch, keep
):
    """A run longer than a slice goes to its part as it is formatted (never held as
    one text): the same part file, name (its checksum), trace and kept columns."""
    import numpy as np

    from ledger.contract import PARTS_DIR, PARTS_HEADER_FILE, TRACE_FILE
    from ledger.csvtext import LedgerFormatter
    from ledger.read import DIGEST_COLUMNS
    from mission.config import Scenario
    from mission.engine.choose import run_engine
    from mission.engine.model import RequestModel
    from mission.study import worker
    from mission.study.plan import WorkItem

    scenario = Scenario.from_dict({**BLOCK, "clock": {"duration_days": 0.5}, "runs": 1})
    wanted = DIGEST_COLUMNS if keep else ()
    item = WorkItem("cell", (0,), scenario.model_dump(mode="json"), "print", str(tmp_path), wanted)

    def prepared():
        formatter = LedgerFormatter()
        return worker._PreparedScenario(scenario, RequestModel(scenario), formatter)

    result = run_engine(scenario, 0)
    assert result.trace is not None and result.n_rows > 3 * 97
    whole_dir, sliced_dir = tmp_path / "whole", tmp_path / "sliced"
    whole = worker.commit_part(
        whole_dir, worker._formatted("cell", prepared(), result, wanted), "print"
    )
    monkeypatch.setattr(worker, "FORMAT_SLICE_ROWS", 97)
    sliced = worker._stream_commit(sliced_dir, item, prepared(), run_engine(scenario, 0))
    assert sliced.part == whole.part and sliced.rows == whole.rows == result.n_rows
    for name in (f"{PARTS_DIR}/{whole.part}", f"{PARTS_DIR}/{PARTS_HEADER_FILE}", TRACE_FILE):
        assert (sliced_dir / name).read_bytes() == (whole_dir / name).read_bytes(), name
    assert not list((sliced_dir / PARTS_DIR).glob(".*"))  # no temporary file left
    if not keep:
        assert whole.kept is None and sliced.kept is None
        return
    assert set(sliced.kept) == set(whole.kept)
    for name, value in whole.kept.items():
        got = sliced.kept[name]
        if isinstance(value, tuple):
            assert got[1] == value[1], name
            value, got = value[0], got[0]
        assert got.dtype == value.dtype and np.array_equal(got, value, equal_nan=True), name
