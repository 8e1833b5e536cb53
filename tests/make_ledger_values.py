"""Sampled values of run 0's ledger of every cell of every shipped scenario, as
``pandas.read_csv`` read them back from the CSV text written at 74641ee (the last
commit with the hand-written ``%.10g`` printer), and the three small ledgers that
``tests/golden.py`` held as SHA-256 hashes of that text.

Run from the repository root: ``python tests/make_ledger_values.py`` (writes
``tests/data/ledger_values.json`` and ``tests/data/golden_ledgers/*.csv.gz``). Written once
at 74641ee; ``tests/test_ledger_values.py`` reads today's ledgers back and compares
them to 10 significant digits, whatever bytes today's CSV writer chooses.
"""

from __future__ import annotations

import gzip
import io
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from mission.config.grid import expand_sweep

# loaded as a saved scenario: fields added since 74641ee that change the model take
# the behaviour 74641ee had (tests/make_run_sums.py says why)
from mission.config.loading import load_saved_scenario
from mission.engine.choose import iter_runs

SCENARIOS = sorted(Path("scenarios").glob("*.yaml"))
#: rows sampled per cell, evenly spaced (the first and last included)
SAMPLES = 6
DATA = Path(__file__).parent / "data"


def sample(frame: pd.DataFrame) -> dict:
    """Per column: the sum (numbers) and the values at ``SAMPLES`` evenly spaced rows."""
    at = np.unique(np.linspace(0, len(frame) - 1, SAMPLES).round().astype(int)).tolist()
    columns = {}
    for name in frame.columns:
        values = frame[name]
        picked = values.iloc[at].tolist()
        entry: dict = {"at": picked}
        if values.dtype.kind in "fi":
            entry["sum"] = float(values.astype(float).sum())
        columns[name] = entry
    return {"rows": len(frame), "at": at, "columns": columns}


def read_back(text: str) -> pd.DataFrame:
    return pd.read_csv(io.StringIO(text), keep_default_na=False)


def ledger_text(columns: dict) -> str:
    """The run's CSV ledger with its header, as ``ledger.csvtext`` writes it."""
    from ledger.csvtext import LedgerFormatter, header_line

    return header_line(columns) + LedgerFormatter().rows(columns)


def values(path: Path) -> dict:
    out = {}
    for cell in expand_sweep(load_saved_scenario(path)):
        (result,) = iter_runs(cell.scenario, [0])
        out[cell.name] = sample(read_back(ledger_text(result.columns)))
    return out


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).parent))
    from test_tasks import _mixed, small_scenario  # noqa: E402 - the cases golden.py hashed

    from mission.engine.choose import run_engine

    stored = {p.name: values(p) for p in SCENARIOS}
    (DATA / "ledger_values.json").write_text(json.dumps(stored, indent=0, sort_keys=True) + "\n")
    cases = {"small-0": (small_scenario(), 0), "small-1": (small_scenario(), 1)}
    cases["mixed-0"] = (_mixed(), 0)
    (DATA / "golden_ledgers").mkdir(exist_ok=True)
    for name, (scenario, run) in cases.items():
        text = ledger_text(run_engine(scenario, run).columns)
        # mtime 0: the same ledger gives the same file
        packed = gzip.compress(text.encode(), compresslevel=9, mtime=0)
        (DATA / "golden_ledgers" / f"{name}.csv.gz").write_bytes(packed)
