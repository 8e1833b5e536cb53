"""``load_scenario``: a scenario file, with any command-line overrides, read and
validated into a ``Scenario``, every sweep cell included; or a ``ScenarioError``
carrying every problem of the file.
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from mission.config.grid import expand_sweep
from mission.config.paths import set_path
from mission.config.problems import Problem, ScenarioError
from mission.config.scenario import Scenario, validate_data
from mission.config.yaml_reader import read_yaml


def load_scenario(
    path: str | Path, overrides: dict[str, Any] | None = None, saved: bool = False
) -> Scenario:
    """Read and validate a scenario file. ``overrides`` maps dotted paths to values.

    Raises ``ScenarioError`` with every problem found, each naming file, line and field.
    ``saved``: a study folder's own file (``load_saved_scenario``), which may hold what
    an earlier version wrote.
    """
    path = Path(path)
    data, lines = read_yaml(path)
    if not saved:
        _refuse_replaced(data, path, lines)
    if not overrides:
        return _load_data(data, path, lines)
    # The file's own values are validated first: an override must not hide an
    # invalid value that the next run without it would meet.
    problems: list[Problem] = []
    try:
        _load_data(copy.deepcopy(data), path, lines)
    except ScenarioError as exc:
        problems.extend(exc.problems)
    given = f"command line, overriding {path}"
    for dotted, value in overrides.items():
        try:
            set_path(data, dotted, value)
        except KeyError:
            problems.append(
                Problem(
                    given, None, dotted, "cannot be overridden here (its parent is not a mapping)"
                )
            )
    if not problems:
        try:
            return _load_data(data, path, lines)
        except ScenarioError as exc:
            for p in exc.problems:
                if any(p.path == d or p.path.startswith((f"{d}.", f"{d}[")) for d in overrides):
                    p = Problem(given, None, p.path, p.message)
                problems.append(p)
    raise ScenarioError(problems)


#: fields whose default changed the model's behaviour when they were added, with the
#: behaviour before them: a saved scenario written by an earlier version lacks them,
#: and means that behaviour (``load_saved_scenario``)
BEHAVIOUR_BEFORE: dict[tuple[str, ...], Any] = {("assistance", "feedback"): "immediate"}


def load_saved_scenario(path: str | Path, overrides: dict[str, Any] | None = None) -> Scenario:
    """``load_scenario`` of a study folder's own ``scenario.resolved.yaml``: a field it
    lacks because an earlier version wrote it takes the behaviour of that version, so
    that the folder resumes as it was run (and keeps its fingerprint)."""
    data, _ = read_yaml(Path(path))
    before = dict(overrides or {})
    for (*parents, last), value in BEHAVIOUR_BEFORE.items():
        block = data
        for key in parents:
            block = block.get(key) if isinstance(block, dict) else None
        if isinstance(block, dict) and last not in block:
            before.setdefault(".".join((*parents, last)), value)
    return load_scenario(path, before, saved=True)


def _refuse_replaced(data: Any, path: Path, lines: dict) -> None:
    """Fields an earlier version read that a new scenario must write another way."""
    analysis = data.get("analysis") if isinstance(data, dict) else None
    if isinstance(analysis, dict) and analysis.get("sequential") is not None:
        rule = analysis["sequential"]
        fields = ", ".join(f"{k}: {v}" for k, v in rule.items()) if isinstance(rule, dict) else ""
        raise ScenarioError(
            [
                Problem(
                    str(path),
                    lines.get(("analysis", "sequential")),
                    "analysis.sequential",
                    "replaced by the top-level key 'stop', which stops the study (each sweep "
                    "cell) once the rule is met instead of only reporting where it would "
                    f"have: write 'stop: {{{fields}}}' (the same fields) and remove this one",
                )
            ]
        )


def _load_data(data: dict[str, Any], path: Path, lines: dict) -> Scenario:
    scenario = validate_data(data, str(path), lines)
    if scenario.sweep is not None:
        # every cell is validated now, so that no combination fails after runs started
        # the block whose values made the cell (a grid combination, a listed cell, a sample)
        block = {"grid": "grid", "list": "cells"}.get(scenario.sweep.design, "ranges")
        line = lines.get(("sweep", block)) or lines.get(("sweep",))
        try:
            expand_sweep(scenario)
        except ScenarioError as exc:
            raise ScenarioError(
                [
                    Problem(
                        str(path),
                        line,
                        f"sweep.{block}",
                        f"cell {p.file.split(' cell ', 1)[-1]}: {p.path}: {p.message}",
                    )
                    for p in exc.problems
                ]
            ) from None
    return scenario
