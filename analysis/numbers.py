"""One way to write a number in every table and figure text of the analysis.

Four significant digits, but never an exponent for a number a reader takes in at a
glance: a regret of 13,129 beside one of 65.72, not ``1.313e+04`` beside ``65.72``.
Only magnitudes below a thousandth keep an exponent (0.000123 hides its digits).
"""

from __future__ import annotations

import math
from numbers import Integral, Real


def fmt(value: object, digits: int = 4) -> str:
    """``value`` to ``digits`` significant digits below 1000, whole units grouped in
    thousands from 1000 up (never an exponent there); "-" for None, NaN and infinities;
    non-numbers as ``str``."""
    if value is None:
        return "-"
    if isinstance(value, bool) or not isinstance(value, Real):
        return str(value)
    if isinstance(value, Integral):
        return f"{value:,}"
    value = float(value)
    if not math.isfinite(value):
        return "-"
    if abs(value) >= 1000:  # a count or sum: its whole units, grouped in thousands
        return f"{value:,.0f}"
    if value != 0 and abs(value) < 1e-3:
        return f"{value:.{max(digits - 2, 1)}e}"
    text = f"{value:.{digits}g}"
    # 999.97 rounds to 1e+03 at four digits: write it as the whole number it is
    return f"{value:,.0f}" if "e+" in text else text
