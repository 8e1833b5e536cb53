"""``mission-sim validate``, ``schema`` and ``policies``: about scenarios and
policies, without running anything (and without importing pandas)."""

from __future__ import annotations

import argparse
import json
from collections.abc import Callable
from pathlib import Path

from rich.console import Console
from rich.table import Table

from mission.cli.shared import EXIT_BAD_INPUT, say
from mission.config import ScenarioError, expand_sweep, json_schema, load_scenario
from mission.memory import available_memory, estimate_memory, memory_problem


def add_commands(sub) -> dict[str, Callable]:
    val = sub.add_parser("validate", help="check a scenario without running it")
    val.add_argument("scenario", type=Path, nargs="+", help="one or more scenario files")
    sub.add_parser("schema", help="print the JSON Schema of scenario files")
    sub.add_parser("policies", help="list registered policies with parameters and defaults")
    return {"validate": _validate, "schema": _schema, "policies": _policies}


def _validate(args: argparse.Namespace, out: Console, err: Console) -> int:
    status = 0
    for path in args.scenario:
        # each file is reported whole (every problem), then the next one
        try:
            scenario = load_scenario(path)
            cells = expand_sweep(scenario)
        except ScenarioError as exc:
            for problem in exc.problems:
                say(str(problem))
            status = EXIT_BAD_INPUT
            continue
        extra = f", sweep of {len(cells)} cells" if scenario.sweep else ""
        print(
            f"{path}: ok ({len(scenario.actors)} actors, {len(scenario.subtasks)} subtask types, "
            f"{len(scenario.policies)} policies, {scenario.runs} runs{extra})",
            flush=True,
        )
        estimate = estimate_memory(scenario)
        text = estimate.text()
        if scenario.output.keep == "runs":
            # the rows are still made (and the memory taken), then summed: none is kept
            text = text.replace(
                "ledger about", "no per-event ledger kept (output.keep: runs; it would be about", 1
            ).replace(" rows);", " rows));", 1)
        print(f"  {text}", flush=True)
        problem = memory_problem(estimate, available_memory())
        if problem is not None:
            print(f"  warning: {problem.split(' (', 1)[0]}: mission-sim run would refuse it")
    return status


def _schema(args: argparse.Namespace, out: Console, err: Console) -> int:
    print(json.dumps(json_schema(), indent=2))
    return 0


def _policies(args: argparse.Namespace, out: Console, err: Console) -> int:
    import inspect

    from policies import registry

    table = Table(title="registered policies")
    table.add_column("name")
    table.add_column("parameters (defaults)")
    table.add_column("description")
    for name, summary, params in registry.describe():
        shown = ", ".join(
            (p.name if p.default is inspect.Parameter.empty else f"{p.name}={p.default!r}")
            + (f" ({p.expected})" if p.kind != "any" else "")
            for p in params.values()
        )
        table.add_row(name, shown or "-", summary)
    out.print(table)
    return 0
