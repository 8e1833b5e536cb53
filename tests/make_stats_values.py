"""The statistics of a few fixed-seed studies, the values that must not move when their
arithmetic moves to ``scipy.stats`` (issue 27: "tested equal to today's numbers").

Run from the repository root: ``python tests/make_stats_values.py > tests/data/stats_values.json``.
Written once at aba13b5, where the ANOVA's F and p, Tukey's studentized range (fixed
Gauss-Legendre rules) and the Wilcoxon p (normal approximation through scipy.special)
were derived by hand; ``tests/test_statistics.py`` holds scipy's answers to them.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from analysis_fixtures import make_ledger  # noqa: E402

from analysis.oneway import anova, anova_per_event, tukey  # noqa: E402
from analysis.paired import choose_reference, difference_stats, paired_table  # noqa: E402
from analysis.runs import per_run  # noqa: E402
from analysis.stats import regret_curves  # noqa: E402

#: (name, make_ledger's arguments, runs dropped from the last policy: unequal groups)
STUDIES = (
    ("small", {"runs": 5, "events": 40, "seed": 1}, 0),
    ("sixty", {"runs": 60, "events": 30, "seed": 2}, 0),
    (
        "five_policies",
        {
            "runs": 120,
            "events": 25,
            "seed": 3,
            "noise": 0.3,
            "policies": ("random", "informed_static", "linucb_hybrid", "a", "b"),
        },
        17,
    ),
    ("close", {"runs": 40, "events": 50, "seed": 4, "noise": 2.0, "scale": 1e4}, 3),
    # p-values between 1e-4 and 1, where a test's verdict turns
    (
        "null",
        {"runs": 30, "events": 20, "seed": 5, "noise": 1.0, "policies": ("a", "b", "c", "d")},
        0,
    ),
    (
        "weak",
        {
            "runs": 25,
            "events": 20,
            "seed": 6,
            "noise": 4.0,
            "policies": ("random", "a", "informed_static"),
        },
        4,
    ),
)
LEVELS = (0.95, 0.99)


def _floats(values) -> list[float | None]:
    return [None if not np.isfinite(v) else float(v) for v in np.asarray(values, dtype=float)]


def _anova(result) -> dict:
    return {
        "f": _floats([result.f])[0],
        "p": _floats([result.p])[0],
        "eta_squared": _floats([result.eta_squared])[0],
        "df": [result.df_between, result.df_within],
    }


def study_values(kwargs: dict, dropped: int) -> dict:
    ledger = make_ledger(**kwargs)
    if dropped:
        last = ledger["policy"].unique()[-1]
        gone = (ledger["policy"] == last) & (ledger["run"] < dropped)
        ledger = ledger[~gone].reset_index(drop=True)
    runs = per_run(ledger)
    out = {
        "anova_run": _anova(anova(None, runs)),
        "anova_event": _anova(anova_per_event(regret_curves(ledger))),
    }
    for level in LEVELS:
        table = tukey(None, level, runs)
        out[f"tukey_{level}"] = {
            c: _floats(table[c]) for c in ("mean_diff", "ci_low", "ci_high", "p")
        } | {"pairs": [f"{a}-{b}" for a, b in zip(table.policy_a, table.policy_b, strict=True)]}
    paired = paired_table(runs, choose_reference(runs)[0])
    out["paired"] = {
        "rows": [f"{p}:{m}" for p, m in zip(paired.policy, paired.metric, strict=True)],
        **{c: _floats(paired[c]) for c in ("mean_diff", "ci_low", "ci_high", "wilcoxon_p")},
    }
    return out


def wilcoxon_cases() -> list[np.ndarray]:
    """Differences of every kind the Wilcoxon sees: large and small, ties, zeros."""
    rng = np.random.default_rng(51)
    cases = []
    for n in (6, 14, 30, 50, 51, 77, 100, 500):
        d = rng.standard_normal(n) + rng.normal(0, 0.3)
        cases += [d, np.round(d * 3) / 3, np.where(rng.random(n) < 0.3, 0.0, d), np.abs(d) + 1]
    return cases


def main() -> None:
    values = {name: study_values(kwargs, dropped) for name, kwargs, dropped in STUDIES}
    values["wilcoxon_p"] = [difference_stats(d)["wilcoxon_p"] for d in wilcoxon_cases()]
    json.dump(values, sys.stdout, indent=1)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
