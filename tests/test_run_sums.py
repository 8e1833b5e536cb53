"""Every shipped scenario keeps the per-run sums of regret and reward it had at 74641ee
(a scenario added since, such as lunar_outpost.yaml, keeps those stored by the commit
that added it: ``tests/make_run_sums.py``'s ``run_sums`` of that scenario alone).

The engine was rebuilt (issue 26: the world on SimPy's calendar in study mode, one
implementation of each concept): its numbers must not move. Compared to 1e-8 relative,
not to the last bit, so that the test holds on every CPU (a vectorised sum or a
transcendental may round its last bit differently on another machine).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from make_run_sums import SCENARIOS, run_sums

from mission.config import load_scenario

STORED = json.loads((Path(__file__).parent / "data" / "run_sums.json").read_text())


#: a sweep's run 0 of every cell is held to ten digits, row by row, by
#: tests/test_ledger_values.py; here its cells' runs 1 and 2 are left out, so the suite
#: does not simulate every sweep twice (about 40 s)
SWEEPS = {
    "beat_static.yaml",
    "feedback_delay.yaml",
    "regimes.yaml",
    "regimes_2d.yaml",
    "robustness.yaml",
    "scaling.yaml",
    "scaling_no_learning.yaml",
    "sensitivity.yaml",
}


@pytest.mark.slow
@pytest.mark.parametrize(
    "path", [p for p in SCENARIOS if p.name not in SWEEPS], ids=lambda p: p.stem
)
def test_per_run_sums_match_74641ee(path: Path) -> None:
    assert path.name in STORED, f"{path.name} has no stored sums: run tests/make_run_sums.py"
    now = run_sums(path)
    stored = STORED[path.name]
    assert sorted(now) == sorted(stored)
    for cell, policies in stored.items():
        assert sorted(now[cell]) == sorted(policies), cell
        for policy, runs in policies.items():
            flat_now = [x for run in now[cell][policy] for x in run]
            flat_stored = [x for run in runs for x in run]
            assert flat_now == pytest.approx(flat_stored, rel=1e-8, abs=1e-9), (cell, policy)


def test_the_left_out_scenarios_are_the_sweeps() -> None:
    assert {p.name for p in SCENARIOS if load_scenario(p).sweep is not None} == SWEEPS
