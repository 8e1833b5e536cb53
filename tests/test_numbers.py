"""analysis.numbers.fmt: one way to write a number in every table and figure text."""

from __future__ import annotations

import math

import numpy as np
import pytest
from rich.console import Console

from analysis import analyze
from analysis.numbers import fmt
from analysis.report_text import render

try:
    from analysis_fixtures import make_ledger, write_study
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study


@pytest.mark.parametrize(
    ("value", "text"),
    [
        (13129.31, "13,129"),  # was 1.313e+04 beside 70.17
        (65.72, "65.72"),
        (1764.2, "1,764"),
        (-41811.2, "-41,811"),
        (0.0317349, "0.03173"),
        (1.2e-05, "1.20e-05"),
        (0.0, "0"),
        (math.nan, "-"),
        (None, "-"),
        (np.float64(3.3), "3.3"),
        (np.int64(50000), "50,000"),
        (7, "7"),
        ("informed_static", "informed_static"),
    ],
)
def test_fmt(value, text):
    assert fmt(value) == text


def test_the_terminal_explains_the_letters_and_says_reward_is_per_event(tmp_path):
    folder = write_study(tmp_path / "study", make_ledger(runs=3, events=60))
    console = Console(width=200, record=True)
    render(analyze(folder), console)
    text = console.export_text()
    assert "Tukey: policies sharing a letter do not differ" in text
    assert "reward/ev" in text and "mean reward per event" in text
    assert "e+0" not in text
