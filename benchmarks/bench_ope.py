"""The tables of docs/ope.md: OPE estimators against the simulated truth.

    python benchmarks/bench_ope.py FOLDER[=NAME] ... [--group 5] [--json out.json]
    python benchmarks/bench_ope.py --quick      # a 4-run study made on the spot (CI)

Each FOLDER is a study-mode result folder of scenarios/mars_sol_ope.yaml (or a
variant: proficiency growth capped, off). For every logging policy in it and every
target below, ``mission.evaluate.evaluate(..., with_truth=True)``: the whole-folder
error of each estimator, and over groups of ``--group`` runs its bias, RMSE and CI
coverage, plus the bias against the target's value on the logger's path. Prints
markdown tables; ``--json`` keeps every number.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mission.evaluate import evaluate, load_logged  # noqa: E402

TARGETS = (
    ("linucb_hybrid", {}),
    ("informed_static", {}),
    ("softmax_table", {"table": "informed", "temperature": 0.3}),
)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("folders", nargs="*")
    parser.add_argument("--group", type=int, default=5)
    parser.add_argument("--json", type=Path)
    parser.add_argument("--quick", action="store_true", help="a tiny study of its own (CI)")
    args = parser.parse_args()
    if args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            args.folders, args.group = [str(_tiny_study(Path(tmp)))], 2
            _run(args)
        return
    if not args.folders:
        parser.error("give one or more result folders (or --quick)")
    _run(args)


def _tiny_study(tmp: Path) -> Path:
    """A 4-run, half-sol study of scenarios/mars_sol_ope.yaml: proves the path runs."""
    from mission.config import load_scenario
    from mission.study import run_study

    root = Path(__file__).resolve().parents[1]
    overrides = {"runs": 4, "clock.duration_days": 0.5}
    scenario = load_scenario(root / "scenarios" / "mars_sol_ope.yaml", overrides)
    run_study(scenario, tmp / "ope", jobs=1).check()
    return tmp / "ope"


def _run(args: argparse.Namespace) -> None:
    rows = []
    for item in args.folders:
        folder, _, name = item.partition("=")
        name = name or Path(folder).name
        labels = _labels(Path(folder))
        for logging in labels:
            clock = time.perf_counter()
            study = load_logged(Path(folder), logging)
            load_seconds = time.perf_counter() - clock
            for target, params in TARGETS:
                clock = time.perf_counter()
                ev = evaluate(folder, target, params, logging, True, args.group, study=study)
                seconds = time.perf_counter() - clock + load_seconds
                per100 = seconds * 100 / ev.runs
                for est_name, est in ev.estimates["reward"].items():
                    g = ev.groups["reward"].get(est_name)
                    rows.append(
                        {
                            "world": name,
                            "logging": logging,
                            "target": target,
                            "estimator": est_name,
                            "estimate": est.value,
                            "lo": est.lo,
                            "hi": est.hi,
                            "ess": est.ess,
                            "truth": ev.truth["reward"],
                            "on_log": ev.myopic["reward"] if ev.myopic else None,
                            "error": est.value - ev.truth["reward"],
                            "bias": g.bias if g else None,
                            "rmse": g.rmse if g else None,
                            "coverage": g.coverage if g else None,
                            "bias_on_log": g.bias_myopic if g else None,
                            "groups": g.groups if g else 0,
                            "seconds_per_100_runs": per100,
                            "replay_kept": ev.accepted,
                        }
                    )
                print(f"{name} {logging} {target}: {seconds:.1f} s", file=sys.stderr, flush=True)
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    _print(rows)


def _labels(folder: Path) -> list[str]:
    import yaml

    data = yaml.safe_load((folder / "scenario.resolved.yaml").read_text())
    return [p.get("label") or p["name"] for p in data["policies"]]


def _f(x, fmt="+.3f"):
    return "-" if x is None or x != x else format(x, fmt)


def _print(rows: list[dict]) -> None:
    print(
        "| world | logging | target | estimator | truth | estimate | error | bias | RMSE "
        "| coverage | bias vs logged path | s / 100 runs |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        print(
            f"| {r['world']} | {r['logging']} | {r['target']} | {r['estimator']} "
            f"| {r['truth']:.3f} | {r['estimate']:.3f} | {_f(r['error'])} | {_f(r['bias'])} "
            f"| {_f(r['rmse'], '.3f')} | {_f(r['coverage'], '.0%')} | {_f(r['bias_on_log'])} "
            f"| {r['seconds_per_100_runs']:.1f} |"
        )


if __name__ == "__main__":
    main()
