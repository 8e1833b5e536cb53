"""Engine benchmark: events per second per policy, study wall time, memory, speed-up.

    python benchmarks/bench_engine.py            # the full benchmark (several minutes)
    python benchmarks/bench_engine.py --quick    # tiny sizes: proves it runs (CI)
    python benchmarks/bench_engine.py --save     # also write benchmarks/results/<date>-engine.md

An *event* is one assignment decision of one policy. Per-policy figures time one
worker replaying a block of runs with that policy alone (world simulation and
tape included); the study figures run the CLI end to end (ledger written,
analysis and figures done: the README's command) in a subprocess and read its
peak memory.
"""

from __future__ import annotations

import argparse
import datetime as dt
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mission.config import load_scenario  # noqa: E402
from mission.engine.lockstep import run_block  # noqa: E402
from mission.engine.model import RequestModel  # noqa: E402

SIZES = {"2+2": {"crew": 2, "ground": 2}, "10+10": {"crew": 10, "ground": 10}}


def events_per_second(actors: dict, policy: str, runs: int, days: float) -> float:
    scenario = load_scenario(
        ROOT / "scenarios" / "mars_sol.yaml",
        {
            "actors": actors,
            "policies": [{"name": policy}],
            "clock.duration_days": days,
            "output.trace_run": None,
        },
    )
    model = RequestModel(scenario)
    started = time.perf_counter()
    results = run_block(scenario, list(range(runs)), model)
    elapsed = time.perf_counter() - started
    return sum(r.n_rows for r in results) / elapsed


def seconds_per_run(actors: dict, runs: int, days: float) -> float:
    """One worker, the study's five policies, rows formatted: the cost of one run."""
    from mission.ledger import LedgerFormatter

    format_rows = LedgerFormatter().rows  # one worker's formatter, reused run to run

    scenario = load_scenario(
        ROOT / "scenarios" / "mars_sol.yaml",
        {"actors": actors, "clock.duration_days": days, "output.trace_run": None},
    )
    model = RequestModel(scenario)
    started = time.perf_counter()
    for result in run_block(scenario, list(range(runs)), model):
        format_rows(result.columns)
    return (time.perf_counter() - started) / runs


def study(actors: dict, runs: int, jobs: int, days: float) -> tuple[float, float, float]:
    """Wall time (s), time of the runs alone (s) and peak memory (MiB) of a CLI study."""
    with tempfile.TemporaryDirectory() as tmp:
        scenario_file = Path(tmp) / "bench.yaml"
        data = yaml.safe_load((ROOT / "scenarios" / "mars_sol.yaml").read_text())
        data["actors"] = actors
        data["clock"]["duration_days"] = days
        data["name"] = "bench"
        scenario_file.write_text(yaml.safe_dump(data))
        command = [
            sys.executable,
            "-c",
            "import sys; from mission.cli import main; sys.exit(main())",
            str(scenario_file),
            "--runs",
            str(runs),
            "--jobs",
            str(jobs),
            "--out",
            str(Path(tmp) / "out"),
        ]
        started = time.perf_counter()
        before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss
        done = subprocess.run(command, check=True, capture_output=True, cwd=ROOT, text=True)
        elapsed = time.perf_counter() - started
        peak = max(before, resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss) / 1024
        # the CLI reports "N run(s) in S s": the runs without start-up and analysis
        found = re.search(r"run\(s\) in ([0-9.]+) s", done.stdout)
        return elapsed, float(found.group(1)) if found else float("nan"), peak


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CI)")
    parser.add_argument("--save", action="store_true", help="write benchmarks/results/")
    args = parser.parse_args()
    quick = args.quick
    lines = [
        f"# mission-sim engine benchmark, {dt.date.today().isoformat()}",
        "",
        f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"Python {platform.python_version()}",
        "",
    ]
    policies = ["random", "uninformed_static", "informed_static", "linucb_hybrid", "klempucb"]
    extra = ["linucb_disjoint", "linucb_discounted", "lints", "epsilon_greedy"]
    days = 0.05 if quick else 7.0
    block = 2 if quick else 32
    lines += [
        f"## events per second, one worker, block of {block} runs of {days} sols",
        "",
        "| policy | 2+2 | 10+10 |",
        "|---|---|---|",
    ]
    for policy in policies + extra:
        rates = [events_per_second(SIZES[s], policy, block, days) for s in SIZES]
        lines.append(f"| {policy} | {rates[0]:,.0f} | {rates[1]:,.0f} |")
        print(lines[-1], flush=True)
    lines.append("")
    lines += [
        f"## cost of one run (5 study policies, rows formatted), one worker, block of {block}",
        "",
        "| actors | sols | requests per policy | seconds per run |",
        "|---|---|---|---|",
    ]
    for size, sols in (("2+2", days / 2), ("2+2", days), ("10+10", days)):
        cost = seconds_per_run(SIZES[size], block, sols)
        requests = int(round(sols * 24.66 * 12))
        lines.append(f"| {size} | {sols:g} | {requests} | {cost:.4f} |")
        print(lines[-1], flush=True)
    lines.append("")
    runs = 4 if quick else 500
    lines += [
        f"## CLI study, {runs} runs x {days:g} sols x the study's 5 policies (ledger, analysis, figures)",
        "",
        "| actors | jobs | wall time, end to end (s) | of which the runs (s) | peak memory of one process (MiB) |",
        "|---|---|---|---|---|",
    ]
    for size in SIZES:
        elapsed, running, peak = study(SIZES[size], runs, 2, days)
        lines.append(f"| {size} | 2 | {elapsed:.1f} | {running:.1f} | {peak:.0f} |")
        print(lines[-1], flush=True)
    if not quick:  # a speed-up of tiny studies measures process start-up only
        speed_runs = 512  # blocks of 128 runs with 1 worker and with 2: a like-for-like pair
        one, one_runs, _ = study(SIZES["2+2"], speed_runs, 1, days)
        two, two_runs, _ = study(SIZES["2+2"], speed_runs, 2, days)
        lines += [
            "",
            f"## parallel speed-up, 2+2, {speed_runs} runs",
            "",
            f"runs alone: 1 worker {one_runs:.1f} s, 2 workers {two_runs:.1f} s, "
            f"speed-up {one_runs / two_runs:.2f}x; end to end (start-up and analysis are "
            f"serial): {one:.1f} s vs {two:.1f} s, {one / two:.2f}x",
        ]
        print(lines[-1])
    text = "\n".join(lines) + "\n"
    if args.save and not quick:
        out = ROOT / "benchmarks" / "results" / f"{dt.date.today().isoformat()}-engine.md"
        out.write_text(text)
        print(f"written {out}")


if __name__ == "__main__":
    main()
