"""What `pip install .` ships: every package of the source tree, not a hand-kept list."""

from __future__ import annotations

import tomllib
from pathlib import Path

from setuptools import find_packages

ROOT = Path(__file__).resolve().parent.parent


def test_every_subpackage_is_installed():
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    # a fixed `packages = [...]` list once shipped mission/ without mission/config/,
    # and the installed mission-sim failed at its first import
    assert isinstance(config["packages"], dict), "list packages with packages.find, not by hand"
    shipped = set(find_packages(str(ROOT), include=config["packages"]["find"]["include"]))
    in_tree = {
        ".".join(init.parent.relative_to(ROOT).parts)
        for top in ("mission", "policies", "analysis", "ledger")
        for init in (ROOT / top).rglob("__init__.py")
    }
    assert in_tree <= shipped
    assert {"mission.config", "mission.engine", "ledger"} <= shipped
    assert not {p for p in shipped if p.split(".")[0] in {"tests", "benchmarks", "scripts"}}
