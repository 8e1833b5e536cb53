"""What every ``mission-sim`` command shares: exit codes, the argument parser's
error exit, one-line diagnostics, and turning signals into clean stops."""

from __future__ import annotations

import argparse
import contextlib
import shlex
import signal
import sys
from collections.abc import Iterator
from pathlib import Path

EXIT_FAILED_RUNS, EXIT_BAD_INPUT, EXIT_INTERRUPTED, EXIT_TERMINATED = 1, 2, 130, 143


class Parser(argparse.ArgumentParser):
    """argparse, refusing abbreviations: ``--run 5`` was taken as ``--runs 5``, and an
    abbreviation that one more option would make ambiguous breaks scripts later."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # argparse's own exit code 2 is ours for bad input too
        self.print_usage(sys.stderr)
        self.exit(EXIT_BAD_INPUT, f"mission-sim: error: {message}\n")

    def option_names(self) -> list[str]:
        """Every option string this parser takes (``--runs``, ``-h``, ...)."""
        return [o for action in self._actions for o in action.option_strings]


def unrecognized(extra: list[str], known: list[str]) -> str:
    """What argparse left over, said with the option meant where one is close:
    ``unrecognized option --jobz (did you mean --jobs?)``."""
    import difflib

    parts = []
    after_option = False
    for token in extra:
        if not token.startswith("-") or token == "-":
            if not after_option:  # else the unknown option's value, said with it
                parts.append(f"unrecognized argument {token!r}")
            after_option = False
            continue
        after_option = "=" not in token
        name = token.partition("=")[0]
        # an abbreviation is a prefix of the option meant: offer that one first
        close = [o for o in known if o.startswith(name) and name.startswith("--")]
        close = close or difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        hint = f" (did you mean {close[0]}?)" if len(close) >= 1 else ""
        parts.append(f"unrecognized option {name}{hint}")
    return "; ".join(parts)


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises ``Terminated`` (a KeyboardInterrupt), so that a batch system
    stopping the command gets the clean-up and message Ctrl-C gets, and exit 143."""
    from mission.study import Terminated

    def terminated(signum: int, frame: object) -> None:
        raise Terminated

    import threading

    if threading.current_thread() is not threading.main_thread() or signal.getsignal(
        signal.SIGTERM
    ) in (signal.SIG_IGN, None):
        yield
        return
    previous = signal.signal(signal.SIGTERM, terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def stopped(exc: BaseException) -> str:
    from mission.study import Terminated

    return "terminated (SIGTERM)" if isinstance(exc, Terminated) else "interrupted"


def interrupt_code(exc: BaseException) -> int:
    from mission.study import Terminated

    return EXIT_TERMINATED if isinstance(exc, Terminated) else EXIT_INTERRUPTED


def resume_hint(folder: Path, scheduler: str | None = None) -> str:
    """The command that continues the study in ``folder``, as it can be pasted.

    The folder holds the resolved scenario (with the runs and seed of any override),
    so nothing else needs repeating but the scheduler, which a folder must not choose.
    """
    from policies.registry import plugin_modules

    # the plugins, like the scheduler, are the user's choice, never the folder's
    imports = "".join(f"--import {shlex.quote(m)} " for m in plugin_modules())
    hint = f"mission-sim {imports}--resume --out {shlex.quote(str(folder))}"
    return hint + (f" --scheduler {shlex.quote(scheduler)}" if scheduler else "")


def say(message: str) -> None:
    """One diagnostic line on stderr, unwrapped: rich would break ``FILE:LINE: ...``
    lines at the terminal width, and editors and tests match them whole."""
    print(message, file=sys.stderr, flush=True)


def file_error(exc: OSError) -> str:
    """``FILE: what failed`` of an OSError (just what failed when it names no file)."""
    name = f"{exc.filename}: " if exc.filename else ""
    return f"{name}{exc.strerror or exc}"


def incomplete(exc: Exception, hint: str) -> int:
    """The study's ledger is missing or partial: say what, and how to continue."""
    say(f"{exc}; continue with: {hint}")
    return EXIT_FAILED_RUNS


@contextlib.contextmanager
def ignoring_sigint() -> Iterator[None]:
    """Neither Ctrl-C nor SIGTERM cuts a short clean-up (or the final message) short."""
    import threading

    if threading.current_thread() is not threading.main_thread():
        yield  # signals are only ever delivered to the main thread
        return
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {s: signal.signal(s, signal.SIG_IGN) for s in signals}
    try:
        yield
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
