"""examples/: every authoring step validates, the notebook is stored without outputs
and runs from top to bottom (slow: nbclient starts a kernel)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from mission.cli import main

REPO = Path(__file__).resolve().parent.parent
AUTHORING = REPO / "examples" / "authoring"
NOTEBOOK = REPO / "examples" / "notebook.ipynb"
STEPS = sorted(AUTHORING.glob("0*.yaml"))


@pytest.fixture(autouse=True)
def _own_plugin_list(monkeypatch):
    # --import is once a process: keep this file's imports out of other tests' resume
    # hints and work items
    from policies import registry as _registry

    monkeypatch.setattr(_registry, "_PLUGINS", list(_registry._PLUGINS))


def test_the_walk_through_has_five_steps() -> None:
    assert [p.name[:2] for p in STEPS] == ["01", "02", "03", "04", "05"]


@pytest.mark.parametrize("step", STEPS, ids=lambda p: p.name)
def test_each_authoring_step_validates(step: Path, capsys) -> None:
    extra = ["--import", str(AUTHORING / "my_policy.py")] if "own_policy" in step.name else []
    assert main([*extra, "validate", str(step)]) == 0, capsys.readouterr().err
    out = capsys.readouterr().out
    assert "ok (6 actors" in out  # 3 crew + 3 controllers in every step


def test_the_notebook_is_stored_without_outputs() -> None:
    nb = json.loads(NOTEBOOK.read_text())
    code = [c for c in nb["cells"] if c["cell_type"] == "code"]
    assert len(code) >= 6
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in code)


@pytest.mark.slow
def test_the_notebook_runs(monkeypatch) -> None:
    nbformat = pytest.importorskip("nbformat")
    nbclient = pytest.importorskip("nbclient")
    nb = nbformat.read(NOTEBOOK, as_version=4)
    # the kernel imports this checkout (not another install) and runs in the top folder
    monkeypatch.setenv(
        "PYTHONPATH", os.pathsep.join([str(REPO), *filter(None, [os.environ.get("PYTHONPATH")])])
    )
    client = nbclient.NotebookClient(
        nb, timeout=120, kernel_name="python3", resources={"metadata": {"path": str(REPO)}}
    )
    client.execute()  # raises CellExecutionError, with the cell and its traceback
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.outputs]
    assert not [o for o in outputs if o.output_type == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the regret plot
    printed = "".join(o.get("text", "") for o in outputs if o.output_type == "stream")
    assert "linucb_hybrid - informed_static:" in printed
