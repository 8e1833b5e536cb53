"""``mission-sim evaluate``: a target policy's value estimated from a folder's log
(off-policy evaluation), and with ``--truth`` judged against the target replayed in
the same worlds. See docs/ope.md."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

from rich.console import Console

from mission.cli.shared import EXIT_BAD_INPUT, interrupt_code, say, stopped


def add_commands(sub) -> dict[str, Callable]:
    ev = sub.add_parser(
        "evaluate",
        help="estimate another policy's value from a folder's log (off-policy evaluation)",
    )
    ev.add_argument("result", type=Path, help="a study-mode result folder with a randomised logger")
    ev.add_argument("--policy", required=True, help="the target policy's registry name")
    ev.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="K=V",
        help="a target parameter (repeatable), its value read as YAML: --param alpha=0.5",
    )
    ev.add_argument("--logging", metavar="LABEL", help="the logging policy's label in the folder")
    ev.add_argument(
        "--truth",
        action="store_true",
        help="replay the target in the same worlds and report each estimator's error",
    )
    ev.add_argument(
        "--group",
        type=int,
        default=5,
        metavar="K",
        help="with --truth: runs per independent evaluation for bias, RMSE, coverage (default 5)",
    )
    ev.add_argument("--seed", type=int, default=0, help="bootstrap and replay seed (default 0)")
    ev.add_argument("--no-figures", action="store_true")
    return {"evaluate": evaluate_command}


def parse_params(items: list[str]) -> dict[str, Any]:
    """``["k=v", ...]`` -> ``{k: v}``, each value read as a YAML scalar; ValueError."""
    import yaml

    from mission.config import read_scalar

    params: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--param {item}: expected KEY=VALUE, such as alpha=0.5")
        try:
            # a value as a scenario file reads it: 1e-1 is a number, 010 is refused
            value = read_scalar(text) if text.strip() else None
        except ValueError as exc:
            raise ValueError(f"--param {item}: {exc}") from None
        except yaml.YAMLError:
            raise ValueError(
                f"--param {item}: {text!r} is not a value (a number, true, a word)"
            ) from None
        if isinstance(value, dict | list):
            raise ValueError(f"--param {item}: expected a single value, got {type(value).__name__}")
        params[key.strip()] = value
    return params


def evaluate_command(args: argparse.Namespace, out: Console, err: Console) -> int:
    from mission.evaluate import EvaluationError, evaluate
    from mission.study import StudyError, lock_folder

    try:
        params = parse_params(args.param)
    except ValueError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    if args.group < 2:
        say(f"--group {args.group}: expected at least 2 runs per group (a CI needs two worlds)")
        return EXIT_BAD_INPUT
    result = args.result
    if not result.is_dir():
        say(f"{result}: no such result folder")
        return EXIT_BAD_INPUT
    try:
        lock = lock_folder(result, study=False)  # it reads the ledger and writes figures
    except StudyError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    try:
        evaluation = evaluate(
            result, args.policy, params, args.logging, args.truth, args.group, args.seed
        )
        render(evaluation, out)
        if args.truth and not args.no_figures:
            paths = write_figure(evaluation, result)
            out.print(f"figure: {paths[0]} (and .svg)", highlight=False)
    except EvaluationError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        say(f"{stopped(exc)} during the evaluation; nothing was written")
        return interrupt_code(exc)
    finally:
        lock.release()
    return 0


def _target_text(evaluation) -> str:
    params = ", ".join(f"{k}={v}" for k, v in evaluation.params.items())
    return f"{evaluation.target}({params})"


def _num(x: float, digits: int = 4, sign: bool = False) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x:+.{digits}f}" if sign else f"{x:.{digits}f}"


def render(evaluation, out: Console) -> None:
    from rich.table import Table

    from analysis.ope import APPLIES

    ev = evaluation
    out.print(
        f"target {_target_text(ev)} ({ev.kind}) from the log of {ev.logging} ({ev.logging_name}): "
        f"{ev.runs} runs x {ev.events} events; replay kept {100 * ev.accepted:.1f}% of events",
        highlight=False,
    )
    for warning in ev.warnings:
        say(f"warning: {warning}")
    if ev.kind == "learning":
        out.print(
            "a learning target changes with what it sees: only replay applies "
            "(DM, IPS, SNIPS, clipped IPS and DR reweight fixed decisions)",
            highlight=False,
        )
    for outcome in ("reward", "regret"):
        table = Table(title=f"mean {outcome} per event of the target", title_justify="left")
        for col in ("estimator", "applies to", "estimate", "95% CI", "ESS"):
            table.add_column(col, justify="left" if col in ("estimator", "applies to") else "right")
        if ev.truth is not None:
            table.add_column("truth", justify="right")
            table.add_column("error", justify="right")
            table.add_column("in CI", justify="right")
        for name, est in ev.estimates[outcome].items():
            row = [
                name,
                f"{APPLIES[name]} targets",
                _num(est.value),
                f"[{_num(est.lo)}, {_num(est.hi)}]",
                f"{est.ess:,.0f}",
            ]
            if ev.truth is not None:
                t = ev.truth[outcome]
                row += [_num(t), f"{est.value - t:+.4f}", "yes" if est.covers(t) else "no"]
            table.add_row(*row)
        out.print(table)
    if ev.truth is not None and ev.myopic is not None:
        out.print(
            f"the fixed target's value on the logger's path (proficiency as the logger raised "
            f"it): reward {ev.myopic['reward']:.4f}; its own runs: {ev.truth['reward']:.4f}",
            highlight=False,
        )
    if ev.groups:
        table = Table(
            title=f"over {next(iter(ev.groups['reward'].values())).groups} groups of "
            f"{ev.group_size} runs (mean reward per event)",
            title_justify="left",
        )
        for col in ("estimator", "bias", "RMSE", "CI coverage", "bias vs logged path"):
            table.add_column(col, justify="left" if col == "estimator" else "right")
        for name, g in ev.groups["reward"].items():
            table.add_row(
                name,
                _num(g.bias, sign=True),
                _num(g.rmse),
                f"{100 * g.coverage:.0f}%",
                _num(g.bias_myopic, sign=True),
            )
        out.print(table)
    seconds = ", ".join(f"{k} {v:.2f} s" for k, v in ev.seconds.items())
    out.print(f"time: {seconds}", highlight=False)


def write_figure(evaluation, folder: Path) -> list[Path]:
    from analysis.ope.figure import estimate_figure

    ev = evaluation
    rows = [(n, e.value, e.lo, e.hi) for n, e in ev.estimates["reward"].items()]
    groups = ev.groups.get("reward", {})
    return estimate_figure(
        rows,
        ev.truth["reward"],
        folder / "figures" / f"ope_{ev.target}_from_{ev.logging}",
        f"{_target_text(ev)} from the log of {ev.logging}: {ev.runs} runs",
        myopic=ev.myopic["reward"] if ev.myopic else None,
        group_errors={n: g.errors for n, g in groups.items()},
        coverage={n: g.coverage for n, g in groups.items()},
    )
