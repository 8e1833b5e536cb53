"""``mission-sim compare A B [C ...]``: result folders side by side, paired when their
worlds are the same (same world and seed), unpaired (Welch) otherwise, and it says
which and why.

Without ``--out`` it only prints (nothing is written, so comparing never touches the
folders compared or the current directory); with ``--out DIR`` it also writes
``DIR/compare.csv`` and ``DIR/figures/compare.png`` and ``.svg``.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path

from rich.console import Console

from mission.cli.shared import EXIT_BAD_INPUT, file_error, interrupt_code, say, stopped


def add_commands(sub) -> dict[str, Callable]:
    cmp = sub.add_parser(
        "compare",
        help="result folders side by side (paired when they share worlds and seeds)",
        description=__doc__.split("\n\n")[0].replace("``", ""),
    )
    cmp.add_argument("results", type=Path, nargs="+", metavar="RESULT_DIR")
    cmp.add_argument(
        "--reference",
        default=None,
        help="the label every policy is compared with (default: the first folder's "
        "analysis.crossover_reference, else the lowest mean final regret); a label in "
        "several folders is LABEL@FOLDER",
    )
    cmp.add_argument(
        "--out",
        type=Path,
        default=None,
        help="write compare.csv and figures/compare.png/.svg here (default: print only)",
    )
    return {"compare": compare_command}


def compare_command(args: argparse.Namespace, out: Console, err: Console) -> int:
    from analysis.comparison import CompareError, compare
    from ledger.checked import LedgerError

    if args.out is not None and args.out.exists() and not args.out.is_dir():
        say(f"{args.out}: --out must be a folder (it is a file)")
        return EXIT_BAD_INPUT
    try:
        result = compare(args.results, reference=args.reference)
    except CompareError as exc:
        say(str(exc))
        return EXIT_BAD_INPUT
    except LedgerError as exc:
        say(f"{exc}; nothing compared (the ledger is refused, not repaired)")
        return EXIT_BAD_INPUT
    except (FileNotFoundError, ValueError) as exc:
        say(f"compare: {exc}")
        return EXIT_BAD_INPUT
    except OSError as exc:
        say(f"compare: {file_error(exc)}")
        return EXIT_BAD_INPUT
    except KeyboardInterrupt as exc:
        say(f"{stopped(exc)} during compare; nothing was written")
        return interrupt_code(exc)
    _render(result, out)
    if args.out is not None:
        return _write(result, args.out, out)
    return 0


def _render(result, out: Console) -> None:
    from analysis.comparison import runs_per_folder
    from analysis.report_text import paired_rich_table

    runs = ", ".join(f"{name} ({n} runs)" for name, n in runs_per_folder(result).items())
    out.print(f"[bold]Compare[/bold] {runs}", highlight=False)
    test = "Wilcoxon signed-rank" if result.design == "paired" else "Welch's t-test"
    out.print(f"[bold]{result.design.capitalize()}[/bold] ({test}): {result.why}", highlight=False)
    table = result.table.rename(columns={"p": "wilcoxon_p"})
    caption = (
        "policy - reference per run; lower in = share of paired runs where the policy is below"
        if result.design == "paired"
        else "policy mean - reference mean over runs; unpaired, so no per-run share"
    )
    out.print(
        paired_rich_table(
            table,
            f"Each policy against {result.reference} ({result.reference_why})",
            caption,
            p_name="Wilcoxon p" if result.design == "paired" else "Welch p",
        )
    )


def _write(result, folder: Path, out: Console) -> int:
    from analysis.comparison import write_compare_figure
    from ledger.contract import COMPARE_FILE
    from ledger.files import atomic_write

    try:
        folder.mkdir(parents=True, exist_ok=True)
        atomic_write(folder / COMPARE_FILE, result.csv())
        paths = write_compare_figure(folder, result)
    except OSError as exc:
        say(f"{folder}: {file_error(exc)}")
        return EXIT_BAD_INPUT
    out.print(
        f"{folder / COMPARE_FILE} and {len(paths)} figure file(s) written to {folder}",
        highlight=False,
    )
    return 0
