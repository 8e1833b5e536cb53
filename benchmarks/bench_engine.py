"""Engine benchmark: events per second per policy, study wall time, memory, speed-up.

    python benchmarks/bench_engine.py                    # this tree alone (several minutes)
    python benchmarks/bench_engine.py --baseline a2cda6f # side by side with an old commit
    python benchmarks/bench_engine.py --quick            # tiny sizes: proves it runs (CI)
    python benchmarks/bench_engine.py --save             # also write benchmarks/results/<date>-engine.md

With ``--baseline REV`` the old commit is checked out into a temporary git worktree
(removed at the end) and every measurement runs once per side, alternating old and
new, ``--pairs`` times; the tables give medians and the ratio old / new (above 1:
the new code is faster). Each side runs its own code and its own scenario files
(``PYTHONPATH`` = that tree, the CLI through ``from mission.cli import main``, which
both the old module and the new package provide). On a shared machine the numbers
are noisy: alternating pairs and medians keep a slow spell from favouring one side.

An *event* is one assignment decision of one policy. Per-policy figures time one
worker replaying a block of runs with that policy alone (world simulation and tape
included, CPU time of that process). The study targets run the CLI end to end (ledger
written, analysis and figures: the README's command) in a subprocess; peak memory is
sampled from ``/proc``: the total PSS of the subprocess and its workers (shared library
pages counted once, every second) and the largest peak RSS (VmHWM) of any one of them.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import platform
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import cpu_timeline  # beside this file (a script's folder is on sys.path)

ROOT = Path(__file__).resolve().parents[1]
CLI = "import sys; from mission.cli import main; sys.exit(main())"
STUDY_POLICIES = ["random", "uninformed_static", "informed_static", "linucb_hybrid", "klempucb"]
EXTRA_POLICIES = ["linucb_disjoint", "linucb_discounted", "lints", "epsilon_greedy"]
SIZES = {"2+2": {"crew": 2, "ground": 2}, "10+10": {"crew": 10, "ground": 10}}

# Run inside each tree, one process per side: events per CPU second of run_block for
# each (size, policy), imports excluded, and for an old tree that had Numba kernels
# (before issue 26) their loading too, as its study's parent loaded them before the fork.
RATE_SNIPPET = """
import json, sys, time
from mission.config import load_scenario
from mission.engine.lockstep import run_block
from mission.engine.model import RequestModel
cases, runs, days = json.loads(sys.argv[1])
rates = []
for actors, policy in cases:
    scenario = load_scenario("scenarios/mars_sol.yaml", {
        "actors": actors, "policies": [{"name": policy}],
        "clock.duration_days": days, "output.trace_run": None})
    model = RequestModel(scenario)
    try:  # an old tree's compiled kernels: loaded, not an event's cost
        from policies.registry import prepare_process
        prepare_process([policy])
    except ImportError:  # none: a tree without kernels (or from before the hook)
        pass
    try:  # and its engine's own decision kernel, as its study's worker loaded it
        from mission.engine.kernel import compiled_kernels
        compiled_kernels()
    except ImportError:
        pass
    started = time.process_time()
    rows = sum(r.n_rows for r in run_block(scenario, list(range(runs)), model))
    rates.append(rows / (time.process_time() - started))
print(json.dumps(rates))
"""


@dataclass
class Study:
    wall: float  # end to end, s
    runs: float  # the CLI's "N run(s) in S s"
    peak_mib: float  # peak total PSS of the process tree
    process_mib: float  # peak RSS of its largest process
    runs_cores: float  # cores the process tree kept busy while the runs ran


def _env(tree: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(tree), "PYTHONHASHSEED": "0"}


def _tree_pss(pids: list[int]) -> int:
    """Total proportional set size (PSS: shared pages split between their users, so
    numpy's libraries count once) of ``pids``, in bytes."""
    total = 0
    for p in pids:
        try:
            with open(f"/proc/{p}/smaps_rollup") as f:
                fields = dict(line.split(":", 1) for line in f if ":" in line)
            total += int(fields["Pss"].split()[0]) * 1024
        except (OSError, ValueError, KeyError):
            continue
    return total


def _largest_peak(pids: list[int]) -> int:
    """The largest peak RSS (the kernel's VmHWM, a high-water mark) of ``pids``, in bytes."""
    largest = 0
    for p in pids:
        try:
            with open(f"/proc/{p}/status") as f:
                fields = dict(line.split(":", 1) for line in f if ":" in line)
            largest = max(largest, int(fields["VmHWM"].split()[0]) * 1024)
        except (OSError, ValueError, KeyError):
            continue
    return largest


#: seconds between samples of the peak RSS (cheap) and of the tree's PSS: reading
#: smaps_rollup walks a process's page tables under its memory lock, and doing that
#: every 50 ms slowed a 2-worker study's runs by a quarter (18.2 s vs 13.9 s)
RSS_EVERY, PSS_EVERY = 0.1, 1.0


def run_measured(command: list[str], tree: Path, cwd: Path) -> Study:
    """One CLI command's wall time, its runs' time (the CLI's ``run(s) in T s`` line),
    peak tree PSS and peak RSS of one process (MiB), and the cores its process tree
    kept busy while its runs ran (the T seconds before that line appeared)."""
    peak = [0, 0]
    last_pss = [-PSS_EVERY]

    def memory(pids: list[int]) -> None:
        peak[1] = max(peak[1], _largest_peak(pids))
        if time.perf_counter() - last_pss[0] >= PSS_EVERY:
            peak[0] = max(peak[0], _tree_pss(pids))
            last_pss[0] = time.perf_counter()

    got = cpu_timeline.watch(command, RSS_EVERY, memory, cwd=cwd, env=_env(tree))
    if got["returncode"] != 0:
        raise SystemExit(
            f"{' '.join(command[3:])} in {tree} failed ({got['returncode']}):\n{got['errors']}"
        )
    runs = got["runs"][0][1] if got["runs"] else float("nan")
    spans = cpu_timeline.runs_cores(got)
    cores = spans[0][2] if spans else float("nan")
    return Study(got["wall"], runs, peak[0] / 2**20, peak[1] / 2**20, cores)


def study(tree: Path, scenario: str, runs: int, jobs: int, days: float | None, extra=()) -> Study:
    """One CLI study of ``tree``'s own ``scenario`` (ledger, analysis and figures)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = tree / scenario
        if days is not None:  # --quick: a shortened copy of the tree's own file
            import yaml

            data = yaml.safe_load(path.read_text())
            data["clock"]["duration_days"] = days
            path = Path(tmp) / Path(scenario).name
            path.write_text(yaml.safe_dump(data))
        command = [sys.executable, "-c", CLI, str(path), "--runs", str(runs)]
        command += ["--jobs", str(jobs), "--out", str(Path(tmp) / "out"), *extra]
        return run_measured(command, tree, Path(tmp))


def accepts_parquet(tree: Path) -> bool:
    """Whether ``tree``'s CLI has ``--format parquet`` (read from ``mission-sim run --help``)."""
    done = subprocess.run(
        [sys.executable, "-c", CLI, "run", "--help"],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
    )
    return "--format" in done.stdout and "parquet" in done.stdout


def events_per_second(tree: Path, cases: list, runs: int, days: float) -> list[float]:
    """Events per CPU second of each ``(actors, policy)`` case, in one process of ``tree``."""
    arg = json.dumps([cases, runs, days])
    done = subprocess.run(
        [sys.executable, "-c", RATE_SNIPPET, arg],
        cwd=tree,
        env=_env(tree),
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


class Baseline:
    """A temporary detached git worktree of ``rev``, removed on exit."""

    def __init__(self, rev: str):
        self.rev = rev
        self.path = Path(tempfile.mkdtemp(prefix="bench-baseline-")) / "tree"

    def __enter__(self) -> Path:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "add", "--detach", str(self.path), self.rev],
            check=True,
            capture_output=True,
        )
        return self.path

    def __exit__(self, *exc) -> None:
        subprocess.run(
            ["git", "-C", str(ROOT), "worktree", "remove", "--force", str(self.path)],
            capture_output=True,
        )
        shutil.rmtree(self.path.parent, ignore_errors=True)


def _byte_compiled(tree: Path) -> None:
    """Write the bytecode of ``tree``'s packages, as ``pip install`` does for a user.

    Without it a side whose tree was never imported with bytecode writing on (a fresh
    worktree, or PYTHONDONTWRITEBYTECODE=1 in the environment) compiles its modules
    from source in every process of every study: about 0.2 s of CPU each, which would
    count against that side alone.
    """
    packages = [str(tree / p) for p in ("mission", "analysis", "policies") if (tree / p).is_dir()]
    subprocess.run([sys.executable, "-m", "compileall", "-q", *packages], check=True)


def _med(values: list[float]) -> float:
    return statistics.median(values)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true", help="tiny sizes (CI)")
    parser.add_argument("--save", action="store_true", help="write benchmarks/results/")
    parser.add_argument("--baseline", metavar="REV", help="old commit to compare side by side")
    parser.add_argument("--pairs", type=int, default=None, help="old/new pairs (default 3)")
    parser.add_argument("--skip-rates", action="store_true", help="no per-policy table")
    parser.add_argument("--skip-speedup", action="store_true", help="no 1-vs-2-worker study")
    parser.add_argument("--skip-studies", action="store_true", help="no CLI study targets")
    args = parser.parse_args()
    # SIGTERM unwinds like Ctrl-C, so the baseline worktree is removed either way
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    quick = args.quick
    pairs = args.pairs or (1 if quick else 3)
    days = 0.05 if quick else None  # None: the scenario files' own 7 sols
    runs = 4 if quick else 500
    block = 2 if quick else 32

    with Baseline(args.baseline) if args.baseline else _NoBaseline() as old:
        sides = {"new": ROOT} if old is None else {"old": old, "new": ROOT}
        for tree in sides.values():
            _byte_compiled(tree)
        head = subprocess.run(
            ["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True
        ).stdout.strip()
        lines = [
            f"# mission-sim engine benchmark, {dt.date.today().isoformat()}",
            "",
            f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
            f"Python {platform.python_version()}; new = {head} (working tree)"
            + (f", old = {args.baseline}" if old else ""),
            "",
            f"command: `python benchmarks/bench_engine.py {' '.join(sys.argv[1:])}`",
            "",
        ]

        def emit(line: str = "") -> None:
            lines.append(line)
            print(line, flush=True)

        if not args.skip_rates:
            emit(f"## events per second, one worker (CPU time), block of {block} runs")
            emit()
            names = list(sides)
            head_cells = " | ".join(f"{s} {n}" for s in SIZES for n in names)
            emit(f"| policy | {head_cells} |" + (" ratio 2+2 | ratio 10+10 |" if old else ""))
            emit("|---" * (1 + len(SIZES) * len(names) + (2 if old else 0)) + "|")
            cases = [(SIZES[s], p) for p in STUDY_POLICIES + EXTRA_POLICIES for s in SIZES]
            found: dict[str, list[list[float]]] = {n: [] for n in sides}
            for i in range(pairs if old else 1):
                for name in list(sides) if i % 2 == 0 else list(sides)[::-1]:
                    found[name].append(events_per_second(sides[name], cases, block, days or 7.0))
            med = {n: [_med(c) for c in zip(*v, strict=True)] for n, v in found.items()}
            for i, policy in enumerate(STUDY_POLICIES + EXTRA_POLICIES):
                rate = {
                    (s, n): med[n][i * len(SIZES) + j] for j, s in enumerate(SIZES) for n in sides
                }
                cells = " | ".join(f"{rate[s, n]:,.0f}" for s in SIZES for n in names)
                ratios = (
                    " "
                    + " | ".join(f"{rate[s, 'new'] / rate[s, 'old']:.2f}x" for s in SIZES)
                    + " |"
                    if old
                    else ""
                )
                emit(f"| {policy} | {cells} |{ratios}")
            emit()

        if not args.skip_studies:
            targets = [("2+2, CSV", "scenarios/mars_sol.yaml", ())]
            parquet_new = accepts_parquet(ROOT)
            if parquet_new:
                targets.append(("2+2, parquet", "scenarios/mars_sol.yaml", ("--format", "parquet")))
            targets.append(("10+10, CSV", "scenarios/mars_sol_10x10.yaml", ()))
            emit(
                f"## CLI study, {runs} runs, 2 workers, ledger + analysis + figures"
                f" ({pairs} alternating pair(s), medians)"
            )
            emit()
            if not parquet_new:
                emit(
                    "target 2+2 parquet skipped: this tree's `mission-sim run --help` offers no "
                    "`--format parquet`"
                )
                emit()
            if old:
                emit(
                    "| target | old wall (s) | new wall (s) | ratio | old runs (s) | new runs (s) "
                    "| old peak tree / process (MiB) | new peak tree / process (MiB) | new walls |"
                )
                emit("|---|---|---|---|---|---|---|---|---|")
            else:
                emit("| target | wall (s) | runs (s) | peak tree / process (MiB) | walls |")
                emit("|---|---|---|---|---|")
            for label, scenario, extra in targets:
                got: dict[str, list[Study]] = {n: [] for n in sides}
                for i in range(pairs):
                    # alternate which side goes first, so drift in machine speed evens out
                    order = list(sides) if i % 2 == 0 else list(sides)[::-1]
                    for name in order:
                        # the old side always writes CSV: the target is against today's ledger
                        ext = extra if name == "new" else ()
                        got[name].append(study(sides[name], scenario, runs, 2, days, ext))
                med = {
                    n: (
                        _med([s.wall for s in v]),
                        _med([s.runs for s in v]),
                        f"{max(s.peak_mib for s in v):.0f} / {max(s.process_mib for s in v):.0f}",
                    )
                    for n, v in got.items()
                }
                walls = ", ".join(f"{s.wall:.1f}" for s in got["new"])
                if old:
                    o, n = med["old"], med["new"]
                    emit(
                        f"| {label} | {o[0]:.1f} | {n[0]:.1f} | {o[0] / n[0]:.2f}x | {o[1]:.1f} "
                        f"| {n[1]:.1f} | {o[2]} | {n[2]} | {walls} |"
                    )
                else:
                    n = med["new"]
                    emit(f"| {label} | {n[0]:.1f} | {n[1]:.1f} | {n[2]} | {walls} |")
            emit()

        if not quick and not args.skip_speedup:  # tiny studies measure start-up only
            speed_runs = 512  # blocks of 128 runs with 1 worker and with 2: like for like
            # alternating, as the pairs above: one measurement each swung by 1.6x here
            # (a previous study's 2.4 GB still being written back to the disk)
            ones, twos = [], []
            for _ in range(pairs):
                ones.append(study(ROOT, "scenarios/mars_sol.yaml", speed_runs, 1, None))
                twos.append(study(ROOT, "scenarios/mars_sol.yaml", speed_runs, 2, None))
            one, two = (
                Study(*(_med([getattr(s, f) for s in group]) for f in Study.__dataclass_fields__))
                for group in (ones, twos)
            )
            emit(f"## parallel speed-up (new), 2+2, {speed_runs} runs ({pairs} pair(s), medians)")
            emit()
            emit(
                f"runs alone: 1 worker {one.runs:.1f} s, 2 workers {two.runs:.1f} s, "
                f"speed-up {one.runs / two.runs:.2f}x; end to end (start-up and analysis are "
                f"serial): {one.wall:.1f} s vs {two.wall:.1f} s, {one.wall / two.wall:.2f}x; "
                f"peak tree PSS {one.peak_mib:.0f} vs {two.peak_mib:.0f} MiB, largest process "
                f"{one.process_mib:.0f} vs {two.process_mib:.0f} MiB; runs with 2 workers: "
                + ", ".join(f"{s.runs:.1f}" for s in twos)
                + " s, with 1: "
                + ", ".join(f"{s.runs:.1f}" for s in ones)
                + " s"
            )
            emit()
            # the speed-up is exactly (cores busy with 2 / with 1) x (CPU per run with 1 /
            # with 2): one worker already keeps more than a core busy (its commit thread
            # checksums and writes a run while the next is formatted), and the CPU a run
            # takes differs between the two set-ups; both are shown, so that a speed-up
            # can be read as the one or the other
            cpu_ms = [1000 * s.runs * s.runs_cores / speed_runs for s in (one, two)]
            emit(
                f"cores in use while the runs ran: 1 worker {one.runs_cores:.2f}, 2 workers "
                f"{two.runs_cores:.2f} ({two.runs_cores / one.runs_cores:.2f}x); CPU per run "
                f"{cpu_ms[0]:.1f} vs {cpu_ms[1]:.1f} ms ({cpu_ms[0] / cpu_ms[1]:.2f}x); the "
                "speed-up is their product (benchmarks/cpu_timeline.py draws either over time)"
            )
    text = "\n".join(lines) + "\n"
    if args.save and not quick:
        out = ROOT / "benchmarks" / "results" / f"{dt.date.today().isoformat()}-engine.md"
        out.write_text(text)
        print(f"written {out}")


class _NoBaseline:
    def __enter__(self) -> None:
        return None

    def __exit__(self, *exc) -> None:
        return None


if __name__ == "__main__":
    main()
