"""Cost of one select + update for every registered policy, with 4 and 20 actors.

Usage: ``python benchmarks/bench_policies.py [--quick]``. For each policy and each
actor count, a random stream (k = 2 shared features, d = 4 actor features, 3
subtask types, about 80% of actors available) is pre-generated; the script times
``blocks`` blocks of ``decisions`` select+update pairs and prints the median cost
per pair in microseconds; then the cost per decision when 32 runs share each step
(``policies.lanes``, what the study-mode engine does). ``--quick`` runs tiny sizes
(a smoke test for CI).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policies import registry  # noqa: E402
from policies.base import Request, Setting  # noqa: E402

K, D, SUBTASKS = 2, 4, 3


def make_setting(n: int, rng: np.random.Generator) -> Setting:
    return Setting(
        actor_names=tuple(f"a{i}" for i in range(n)),
        actor_kinds=("crew",) * n,
        subtask_names=tuple(f"s{j}" for j in range(SUBTASKS)),
        shared_features=tuple(f"z{i}" for i in range(K)),
        actor_features=tuple(f"x{i}" for i in range(D)),
        knowledge={
            "success_failure_ratio": rng.uniform(0.5, 3.0, size=(n, SUBTASKS)),
            "informed_table": rng.integers(0, 10, size=(SUBTASKS, n)).astype(float),
        },
    )


def make_stream(n: int, length: int, rng: np.random.Generator) -> list[tuple[Request, float]]:
    theta = rng.normal(size=(SUBTASKS, n, D))
    stream = []
    for t in range(length):
        j = int(rng.integers(SUBTASKS))
        available = rng.random(n) < 0.8
        available[rng.integers(n)] = True
        X = rng.normal(size=(n, D))
        request = Request(j, rng.normal(size=K), X, available, event=t)
        stream.append((request, float(np.clip(1.0 + 0.3 * X[0] @ theta[j, 0], 0.0, 2.5))))
    return stream


def bench(name: str, n: int, blocks: int, decisions: int, warmup: int) -> float:
    """Median microseconds per select+update over ``blocks`` timed blocks."""
    rng = np.random.default_rng(12345)
    setting = make_setting(n, rng)
    stream = make_stream(n, warmup + blocks * decisions, rng)
    policy = registry.make(name, {})
    policy.bind(setting, np.random.default_rng(0))
    for request, reward in stream[:warmup]:
        policy.update(request, policy.select(request), reward)
    costs = []
    for b in range(blocks):
        chunk = stream[warmup + b * decisions : warmup + (b + 1) * decisions]
        start = time.perf_counter()
        for request, reward in chunk:
            policy.update(request, policy.select(request), reward)
        costs.append((time.perf_counter() - start) / decisions * 1e6)
    return float(np.median(costs))


def bench_lanes(name: str, n: int, lanes: int, steps: int) -> float:
    """Microseconds per decision+update when ``lanes`` runs share each step (all available)."""
    from policies.lanes import lanes_of

    rng = np.random.default_rng(12345)
    setting = make_setting(n, rng)
    policy = registry.make(name, {})
    runs = lanes_of(policy, [setting] * lanes, [np.random.default_rng(r) for r in range(lanes)])
    theta = rng.normal(size=(SUBTASKS, n, D))
    stream = [
        (
            rng.integers(SUBTASKS, size=lanes),
            rng.normal(size=(lanes, K)),
            rng.normal(size=(lanes, n, D)),
        )
        for _ in range(steps)
    ]
    rr = np.arange(lanes)
    start = time.perf_counter()
    for e, (j, z, X) in enumerate(stream):
        actors, _ = runs.select_lanes(j, z, X, e, 0.0)
        reward = np.clip(1.0 + 0.3 * (X[rr, actors] * theta[j, actors]).sum(axis=1), 0.0, 2.5)
        runs.update_lanes(j, z, X, actors, reward)
    return (time.perf_counter() - start) / (steps * lanes) * 1e6


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes, for CI")
    args = parser.parse_args(argv)
    blocks, decisions, warmup = (3, 20, 20) if args.quick else (20, 250, 500)
    actor_counts = (4, 20)
    print(f"us per select+update (median of {blocks} blocks of {decisions}; k={K}, d={D})")
    print(f"{'policy':<20}" + "".join(f"{f'{n} actors':>12}" for n in actor_counts) + "   ratio")
    for name in registry.names():
        costs = [bench(name, n, blocks, decisions, warmup) for n in actor_counts]
        cells = "".join(f"{c:12.1f}" for c in costs)
        print(f"{name:<20}{cells}   {costs[1] / costs[0]:5.2f}x", flush=True)
    lanes, steps = (4, 20) if args.quick else (32, 400)
    print(f"\nin lanes (the study-mode engine): us per decision+update, {lanes} runs per step")
    print(f"{'policy':<20}" + "".join(f"{f'{n} actors':>12}" for n in actor_counts) + "   ratio")
    for name in registry.names():
        costs = [bench_lanes(name, n, lanes, steps) for n in actor_counts]
        cells = "".join(f"{c:12.1f}" for c in costs)
        print(f"{name:<20}{cells}   {costs[1] / costs[0]:5.2f}x", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
