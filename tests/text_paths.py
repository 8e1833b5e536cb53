"""Both ways of making the ledger text: the compiled kernel (where Numba works) and numpy.

A test module that imports ``text_path`` runs each of its tests on both; the two
must write the same bytes and keep the same values.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck

from mission import ledger_text

PATHS = [
    pytest.param("kernel", marks=pytest.mark.skipif(
        ledger_text.compiled_kernels() is None, reason="Numba is not installed")),
    pytest.param("numpy"),
]  # fmt: skip


#: for ``@settings``: the fixture only picks a path, which holds for every generated input
ONE_PATH_PER_TEST = [HealthCheck.function_scoped_fixture]


@pytest.fixture(autouse=True, params=PATHS)
def text_path(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch) -> str:
    """Every formatter made in the test uses this path."""
    if request.param == "numpy":
        monkeypatch.setattr(ledger_text, "compiled_kernels", lambda: None)
    assert (ledger_text.ArrowFormatter().kernels is None) == (request.param == "numpy")
    return request.param


def float_texts(values: np.ndarray):
    """``float_texts`` of the test's path: (texts, where, parsed)."""
    kernels = ledger_text.compiled_kernels()  # None on the numpy path (patched)
    return (ledger_text.float_texts if kernels is None else kernels.float_texts)(values)
