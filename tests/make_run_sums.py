"""Per-run sums of regret and reward of every shipped scenario, the values that must
not move while the engine is rebuilt (issue 26's constraint: 1e-8 relative).

Run from the repository root: ``python tests/make_run_sums.py > tests/data/run_sums.json``.
Written once at 74641ee (the last engine with the lone-played humans and Numba kernels);
``tests/test_run_sums.py`` compares today's engine with it. Runs 0..RUNS-1 of every cell.
Each scenario is loaded as a folder's saved scenario is (``load_saved_scenario``): a
field added since 74641ee that changes the model on purpose (``assistance.feedback``)
takes the behaviour 74641ee had, so the engine's numbers are compared like for like.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from mission.config.grid import expand_sweep
from mission.config.loading import load_saved_scenario
from mission.engine.choose import iter_runs

RUNS = 3
SCENARIOS = sorted(Path("scenarios").glob("*.yaml"))


def run_sums(path: Path, runs: int = RUNS) -> dict[str, dict[str, list[list[float]]]]:
    """``{cell: {policy: [[sum of regret, sum of reward] per run]}}`` of ``path``."""
    out: dict[str, dict[str, list[list[float]]]] = {}
    for cell in expand_sweep(load_saved_scenario(path)):
        per_policy: dict[str, list[list[float]]] = {}
        for result in iter_runs(cell.scenario, list(range(runs))):
            c = result.columns
            codes = np.asarray(c["policy"])
            names = c.get("_labels", {}).get("policy")
            for code in dict.fromkeys(codes.tolist()):
                mask = codes == code
                label = names[code] if names is not None else code
                per_policy.setdefault(str(label), []).append(
                    [
                        float(np.sum(np.asarray(c["regret"])[mask])),
                        float(np.sum(np.asarray(c["reward"])[mask])),
                    ]
                )
        out[cell.name] = per_policy
    return out


if __name__ == "__main__":
    json.dump({p.name: run_sums(p) for p in SCENARIOS}, sys.stdout, indent=1, sort_keys=True)
    sys.stdout.write("\n")
