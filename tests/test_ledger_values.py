"""Every shipped scenario's CSV ledger, read back, equals 74641ee's to 10 significant
digits: run 0 of every cell, sampled rows and column sums stored from the ``%.10g``
text of that commit (``tests/make_ledger_values.py``), compared as numbers with a
tolerance, not as bytes (the bytes changed once, with pyarrow's CSV writer). A scenario
added since (lunar_outpost.yaml, feedback_delay.yaml, crew_injury.yaml) is held to the values stored by the commit that added it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from make_ledger_values import SCENARIOS, ledger_text, read_back

from mission.config.grid import expand_sweep
from mission.config.loading import load_saved_scenario
from mission.engine.choose import iter_runs

STORED = json.loads((Path(__file__).parent / "data" / "ledger_values.json").read_text())
#: ten significant digits: two texts of one double differ by at most one unit of the
#: tenth digit (a relative 1e-9), and a sum of many by as little relatively
RTOL = 1.0001e-9
#: sampled sweeps added after 74641ee: every cell's name is held, and the values of
#: these many cells, spread over the design (64 cells of regimes took 19 s; the
#: engine is the same in every cell, so a spread subset guards it as well)
CELLS_HELD = {"regimes.yaml": 8, "regimes_2d.yaml": 6}


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_ledger_read_back_equals_74641ee_to_ten_digits(path: Path) -> None:
    stored = STORED[path.name]
    cells = expand_sweep(load_saved_scenario(path))
    assert sorted(c.name for c in cells) == sorted(stored)
    held = CELLS_HELD.get(path.name)
    if held is not None:
        cells = [cells[round(i)] for i in np.linspace(0, len(cells) - 1, held)]
    for cell in cells:
        (result,) = iter_runs(cell.scenario, [0])
        frame = read_back(ledger_text(result.columns))
        want = stored[cell.name]
        assert len(frame) == want["rows"], cell.name
        # (stored with sorted keys: the order is test_contract's to check)
        assert sorted(frame.columns) == sorted(want["columns"]), cell.name
        for name, entry in want["columns"].items():
            values = frame[name]
            got = values.iloc[want["at"]].tolist()
            if "sum" in entry:
                assert np.allclose(got, entry["at"], rtol=RTOL, atol=0), (cell.name, name)
                total = float(values.astype(float).sum())
                scale = float(values.astype(float).abs().sum()) or 1.0
                assert abs(total - entry["sum"]) <= RTOL * scale, (cell.name, name)
            else:
                assert got == entry["at"], (cell.name, name)
