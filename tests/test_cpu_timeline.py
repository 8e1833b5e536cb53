"""benchmarks/cpu_timeline.py: the cores a command keeps busy, and while its runs ran."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TOOL = ROOT / "benchmarks" / "cpu_timeline.py"

#: one thread busy for 1.2 s of CPU, then idle for 0.6 s, then the line a study prints,
#: its T the wall time since the loop began; and the truth the tool must find: the CPU
#: used over that T (on a loaded machine T stretches and the truth falls with it)
BUSY_THEN_IDLE = """
import time
began = time.perf_counter()
end = time.process_time() + 1.2
while time.process_time() < end:
    pass
time.sleep(0.6)
wall = time.perf_counter() - began
print(f"3 run(s) in {wall:.3f} s -> nowhere", flush=True)
print(f"truth {1.2 / wall:.3f}", flush=True)
time.sleep(0.3)
"""


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="reads /proc (Linux)")
def test_the_cores_while_the_runs_ran_are_measured_from_the_runs_line() -> None:
    done = subprocess.run(
        [sys.executable, str(TOOL), "--every", "0.05", "--", sys.executable, "-c", BUSY_THEN_IDLE],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0, done.stderr
    line = next(x for x in done.stdout.splitlines() if x.startswith("while the runs ran"))
    cores = float(line.split(":")[1].split()[0])
    truth = float(next(x for x in done.stdout.splitlines() if x.startswith("truth")).split()[1])
    # about 0.67 on a quiet machine; samples every 0.05 s and a clock tick of 0.01 s put
    # the window's ends a sample or two off, a few hundredths of a core
    assert abs(cores - truth) <= 0.08, (line, truth)
    assert "3 run(s) in" in done.stdout  # the command's own output is passed on


def test_a_missing_command_is_refused_with_a_message() -> None:
    done = subprocess.run([sys.executable, str(TOOL)], capture_output=True, text=True)
    assert done.returncode != 0 and "give the command" in done.stderr
