"""The up-front estimate of the kept columns decides whether a study's analysis reuses
them or parses its ledger again: it must be close to what is kept, not a blanket guess."""

from __future__ import annotations

from pathlib import Path

import pytest

from ledger.read import DIGEST_COLUMNS
from mission.config import load_scenario
from mission.study import KEEP_BYTES, run_study
from mission.study.plan import kept_bytes_estimate

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_the_estimate_is_near_and_above_the_kept_bytes(tmp_path: Path) -> None:
    scenario = load_scenario(
        ROOT / "scenarios" / "mars_sol.yaml", {"runs": 3, "clock.duration_days": 2}
    )
    report = run_study(scenario, tmp_path / "out", jobs=1, keep=DIGEST_COLUMNS)
    kept = report.take_kept()
    # a name column is kept as (codes, names): its codes take the bytes
    actual = sum(
        sum(getattr(part, "nbytes", 0) for part in column)
        if isinstance(column, tuple)
        else column.nbytes
        for column in kept.values()
    )
    estimate = kept_bytes_estimate(scenario, DIGEST_COLUMNS)
    # above (the cap is never passed by surprise) and within 15% (no study is refused
    # its kept columns for a guess)
    assert actual <= estimate <= 1.15 * actual, (actual, estimate)


def test_the_readme_baseline_of_500_runs_keeps_its_columns() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "mars_sol.yaml", {"runs": 500})
    assert kept_bytes_estimate(scenario, DIGEST_COLUMNS) < KEEP_BYTES
