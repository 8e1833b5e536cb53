"""How many cores a command keeps busy, process by process, over time (Linux ``/proc``).

    python benchmarks/cpu_timeline.py -- mission-sim run scenarios/mars_sol.yaml \\
        --runs 512 --jobs 1 --no-figures --out /tmp/one --force

Every ``--every`` seconds the CPU time (user + system, all threads) of the command and
of every process under it is read from ``/proc``; the table gives, per interval, the
cores each process used (1.00: one core all the time). When the command prints
mission-sim's ``N run(s) in T s`` line, the summary also gives the cores in use while
those runs ran (the ``T`` seconds before the line appeared): one factor of what more
workers gain, the other being the CPU a run takes in each set-up. With ``--jobs 1`` the runs are in the study's own process, yet
it formats one run while a second thread checksums and writes the one before, so one
"worker" already keeps more than one core busy.
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

RUNS_LINE = re.compile(r"run\(s\) in ([0-9.]+) s")
TICKS = os.sysconf("SC_CLK_TCK")


def tree(pid: int) -> list[int]:
    """``pid`` and every process under it."""
    found, todo = [], [pid]
    while todo:
        pid = todo.pop()
        found.append(pid)
        try:
            for task in os.listdir(f"/proc/{pid}/task"):
                with open(f"/proc/{pid}/task/{task}/children") as f:
                    todo.extend(int(c) for c in f.read().split())
        except OSError:
            continue  # it ended between the two reads
    return found


def cpu_seconds(pid: int) -> float | None:
    """User + system CPU seconds of all of ``pid``'s threads; None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / TICKS


def role(pid: int) -> str:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            words = f.read().split(b"\0")
    except OSError:
        return "?"
    text = b" ".join(words).decode(errors="replace")
    if "forkserver" in text:
        return "forkserver"
    if "resource_tracker" in text:
        return "tracker"
    return os.path.basename(words[0].decode(errors="replace")) if words[0] else "?"


def watch(
    command: list[str],
    every: float,
    on_sample: Callable[[list[int]], None] | None = None,
    **popen: Any,
) -> dict:
    """Run ``command`` (``popen``: more ``subprocess.Popen`` arguments) and sample the
    CPU of its process tree every ``every`` seconds; ``on_sample(pids)`` is called at
    each sample with the tree's processes (the engine benchmark reads their memory).

    Returns ``samples`` ((time, {pid: CPU seconds since the sample before})), ``roles``,
    ``output`` (stdout's lines), ``errors`` (stderr), ``runs`` ((time the ``run(s) in T
    s`` line appeared, T)), ``wall`` and ``returncode``.
    """
    started = time.perf_counter()
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen
    )
    output: list[str] = []
    errors: list[str] = []
    runs_seen: list[tuple[float, float]] = []

    def read() -> None:
        for line in proc.stdout:
            output.append(line)
            found = RUNS_LINE.search(line)
            if found:
                runs_seen.append((time.perf_counter() - started, float(found.group(1))))

    readers = [
        threading.Thread(target=read, daemon=True),
        threading.Thread(target=lambda: errors.append(proc.stderr.read()), daemon=True),
    ]
    for reader in readers:
        reader.start()
    last: dict[int, float] = {}
    roles: dict[int, str] = {}
    samples: list[tuple[float, dict[int, float]]] = []
    while proc.poll() is None:
        now = time.perf_counter() - started
        pids = tree(proc.pid)
        if on_sample is not None:
            on_sample(pids)
        used = {}
        for pid in pids:
            seconds = cpu_seconds(pid)
            if seconds is None:
                continue
            roles.setdefault(pid, role(pid) if pid != proc.pid else "main")
            used[pid] = seconds - last.get(pid, 0.0)
            last[pid] = seconds
        samples.append((now, used))
        time.sleep(every)
    wall = time.perf_counter() - started
    for reader in readers:
        reader.join()
    return {
        "samples": samples,
        "roles": roles,
        "output": output,
        "errors": "".join(errors),
        "runs": runs_seen,
        "wall": wall,
        "returncode": proc.returncode,
    }


def cores_between(samples: list[tuple[float, float]], start: float, end: float) -> float:
    """Mean cores in use over [start, end]; ``samples``: (time, CPU seconds used since
    the sample before), each interval counted where it ends."""
    inside = [(t, used) for t, used in samples if start < t <= end]
    if len(inside) < 2:
        return float("nan")
    return sum(used for _, used in inside[1:]) / (inside[-1][0] - inside[0][0])


def runs_cores(watched: dict) -> list[tuple[float, float, float]]:
    """(start, end, cores in use) for each ``run(s) in T s`` line of a ``watch``."""
    totals = [(t, sum(used.values())) for t, used in watched["samples"]]
    return [(at - runs, at, cores_between(totals, at - runs, at)) for at, runs in watched["runs"]]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--every", type=float, default=0.25, help="seconds between samples")
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- the command to run")
    args = parser.parse_args()
    command = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not command:
        parser.error("give the command to measure after --")
    if not os.path.exists("/proc/self/task"):
        raise SystemExit("cpu_timeline reads /proc: Linux only")
    got = watch(command, args.every)
    pids = sorted(got["roles"])
    print("seconds " + " ".join(f"{got['roles'][p][:10]:>10}" for p in pids) + "      all")
    previous = 0.0
    for t, used in got["samples"]:
        span = max(t - previous, 1e-9)
        previous = t
        cells = " ".join(f"{used.get(p, 0.0) / span:10.2f}" for p in pids)
        print(f"{t:7.2f} {cells} {sum(used.values()) / span:8.2f}")
    total = sum(sum(used.values()) for _, used in got["samples"])
    print(
        f"\nwall {got['wall']:.1f} s, CPU {total:.1f} s, {total / got['wall']:.2f} cores on average"
    )
    for start, end, cores in runs_cores(got):
        print(f"while the runs ran ({start:.1f} to {end:.1f} s): {cores:.2f} cores in use")
    if not got["runs"]:
        print("(no 'run(s) in T s' line in the output)")
    sys.stdout.write("".join(got["output"][-3:]))
    if got["returncode"] != 0:
        sys.stderr.write(got["errors"])
        raise SystemExit(f"the command exited with {got['returncode']}")


if __name__ == "__main__":
    main()
