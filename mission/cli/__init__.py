"""The ``mission-sim`` command.

    mission-sim SCENARIO.yaml [--runs N] [--seed S] [--out DIR] [--jobs J]
                              [--resume] [--force] [--scheduler ADDR] [--no-figures]
    mission-sim resume DIR [--jobs J] [--scheduler ADDR] [--no-figures]
    mission-sim validate SCENARIO.yaml [MORE.yaml ...]
    mission-sim schema
    mission-sim policies
    mission-sim analyze RESULT_DIR [--no-figures] [--overwrite]
    mission-sim compare RESULT_DIR RESULT_DIR [...] [--reference LABEL] [--out DIR]
    mission-sim evaluate RESULT_DIR --policy NAME [--param K=V ...] [--logging LABEL] [--truth]
    mission-sim --version

Global: ``--import MODULE`` (repeatable, anywhere on the line) imports a module or
``.py`` file that registers policies (``@policies.register``) before the command
runs, and the study's workers import it too. It runs that code: import only what
you trust. A scenario file alone never imports anything.

Exit codes: 0 done; 1 some runs failed or the study is incomplete; 2 bad input
(scenario, options, output folder, a folder another study holds); 130 interrupted
(SIGINT) and 143 terminated (SIGTERM): finished runs are kept, continue with
``mission-sim resume DIR``.

One module per group of commands; each has ``add_commands(subparsers)``, which
adds its subcommands and returns their handlers, ``handler(args, out, err) -> int``.
A new command is a new module listed in ``_COMMAND_MODULES``, its name in ``COMMANDS``.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from mission.cli.shared import (
    EXIT_BAD_INPUT,
    EXIT_FAILED_RUNS,
    EXIT_INTERRUPTED,
    EXIT_TERMINATED,
    Parser,
    interrupt_code,
    resume_hint,
    say,
    sigterm_as_interrupt,
    stopped,
    unrecognized,
)

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_FAILED_RUNS",
    "EXIT_INTERRUPTED",
    "EXIT_TERMINATED",
    "build_parser",
    "main",
    "resume_hint",
]

#: the command modules, imported when the parser is built, not with this package: a
#: study's figure workers start before them (see ``_start_figure_workers``)
_COMMAND_MODULES = ("run", "info", "analyze", "compare", "evaluate")
#: every command's name, known before the modules that define them are imported
#: (tests check it against the parser)
COMMANDS = ("run", "resume", "validate", "schema", "policies", "analyze", "compare", "evaluate")
#: the commands that draw a study's figures in worker processes (``parallel_drawer``)
DRAWING_COMMANDS = ("run", "resume", "analyze")
#: options that answer without running a command
_ANSWERING = ("-h", "--help", "--version")


def _parser_and_handlers() -> tuple[argparse.ArgumentParser, dict[str, Callable]]:
    import importlib

    parser = Parser(
        prog="mission-sim",
        description="Robots on a Mars mission: whom to ask for help.",
        formatter_class=argparse.RawDescriptionHelpFormatter,  # the epilog's own lines
    )
    parser.add_argument("--version", action="version", version=f"mission-sim {_version()}")
    parser.add_argument(
        "--import",
        dest="plugins",
        action="append",
        default=[],
        metavar="MODULE",
        help="import a module (a name or a .py file) that registers policies, before "
        "anything else; repeatable; it runs that module's code (trust it)",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    handlers: dict[str, Callable] = {}
    for name in _COMMAND_MODULES:
        handlers.update(importlib.import_module(f"mission.cli.{name}").add_commands(sub))
    parser.commands = sub.choices  # each command's own parser, for its options' names
    # `mission-sim SCENARIO.yaml ...` is `run`: its options belong in the first help
    run = sub.choices["run"]
    options = run.format_help().partition("\n\n")[2]
    parser.epilog = (
        "mission-sim SCENARIO.yaml [options] runs a scenario ('run' is the default "
        f"command); its options:\n\n{options}"
        "\nEach command's own options: mission-sim COMMAND --help"
    )
    return parser, handlers


def build_parser() -> argparse.ArgumentParser:
    return _parser_and_handlers()[0]


def _version() -> str:
    from mission.provenance import version

    return version()


def _plugins_first(argv: list[str]) -> tuple[list[str], list[str]]:
    """``--import MODULE`` taken out of ``argv`` wherever it stands (it is global: it
    must also reach `validate`, `policies` and the default `run`), and the rest."""
    plugins, rest = [], []
    it = iter(argv)
    for arg in it:
        if arg == "--import":
            plugins.append(next(it, ""))
        elif arg.startswith("--import="):
            plugins.append(arg.partition("=")[2])
        else:
            rest.append(arg)
    return plugins, rest


def draws_figures(argv: list[str]) -> bool:
    """Whether ``argv`` (without ``--import``) asks for a command that draws a study's
    figures in worker processes; a guess made before the arguments are parsed, and a
    wrong one costs only time (a server left idle, or one the ``Drawer`` starts later)."""
    if not argv or any(a in (*_ANSWERING, "--no-figures") for a in argv):
        return False
    command = argv[0] if argv[0] in COMMANDS else "run"
    return command in DRAWING_COMMANDS


def _start_figure_workers(argv: list[str]) -> None:
    """Start the figure workers' server first, for a command that will draw: its imports
    (matplotlib, pandas: over a second of CPU) then run on a core that this process,
    importing the simulator and reading the scenario on one core, leaves idle,
    instead of competing with the study's workers for both cores later."""
    if draws_figures(argv):
        from analysis.figure_files import start_server

        start_server()


def main(argv: list[str] | None = None) -> int:
    plugins, argv = _plugins_first(list(sys.argv[1:] if argv is None else argv))
    _start_figure_workers(argv)
    from rich.console import Console

    from mission.config import ScenarioError
    from policies import registry

    parser, handlers = _parser_and_handlers()
    if argv and argv[0] not in handlers and argv[0] not in _ANSWERING:
        argv.insert(0, "run")  # also `mission-sim --resume --out DIR`
    args, extra = parser.parse_known_args(argv)
    if extra:
        command = parser.commands[args.command]
        say(unrecognized(extra, command.option_names()))
        command.print_usage(sys.stderr)
        return EXIT_BAD_INPUT
    if "" in plugins:
        say("--import: expected a module name or a .py file after it")
        return EXIT_BAD_INPUT
    try:
        registry.import_plugins(plugins)
    except registry.PluginError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    # rich wraps to 80 columns when output is not a terminal; tables need more
    out = Console() if sys.stdout.isatty() else Console(width=132)
    err = Console(stderr=True) if sys.stderr.isatty() else Console(stderr=True, width=132)
    try:
        with sigterm_as_interrupt():
            return handlers[args.command](args, out, err)
    except ScenarioError as exc:
        for problem in exc.problems:
            say(str(problem))
        return EXIT_BAD_INPUT
    except registry.PluginError as exc:  # an entry point that fails on first lookup
        say(str(exc))
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        say(f"{stopped(exc)} (nothing was running)")
        return interrupt_code(exc)
