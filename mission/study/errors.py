"""What a study raises: the errors the command turns into exit codes and messages."""

from __future__ import annotations


class StudyError(RuntimeError):
    """The study cannot start (output folder conflicts, changed scenario on resume)."""


class StudyIncomplete(RuntimeError):
    """The study stopped, or ended, without ledgers that match its manifest (exit 1).

    Raised by ``run_study`` when the disk refuses a part (the runs committed so far
    are kept) and by ``StudyReport.check`` when a ledger is missing or does not match
    its record. The message says what is missing; ``--resume`` continues the study.
    """


class WorkersGone(RuntimeError):
    """Every worker of the study's cluster is gone: the study stops, its finished runs kept."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled exactly as Ctrl-C is (workers stopped, finished runs kept);
    a subclass so that the command can exit with 143 instead of 130."""


def os_error_text(exc: OSError) -> str:
    """An OSError as the user needs it: what failed, on which file, no traceback."""
    text = exc.strerror or str(exc)
    return f"{text}: {exc.filename}" if exc.filename else text
