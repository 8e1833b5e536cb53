"""``mission-sim analyze`` as a user meets it: a clear message and exit 2 for what it
cannot analyse, never a traceback or a half-written file, and never the study's own
summary.csv replaced by other contents without being asked."""

from __future__ import annotations

import gzip
import subprocess
import sys

import pytest

from ledger.contract import SUMMARY_BESIDE_FILE as SUMMARY_BESIDE
from mission.cli import main

try:
    from analysis_fixtures import make_ledger, write_study, write_sweep
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_study, write_sweep

EXIT_BAD_INPUT = 2


@pytest.fixture
def folder(tmp_path):
    return write_study(tmp_path / "study", make_ledger(runs=3, events=12))


def analyze(capsys, *args: str) -> tuple[int, str, str]:
    code = main(["analyze", *map(str, args), "--no-figures"])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    return code, captured.out, captured.err


def test_a_file_instead_of_a_folder(folder, capsys):
    code, out, err = analyze(capsys, folder / "ledger.csv")
    assert code == EXIT_BAD_INPUT
    assert f"{folder / 'ledger.csv'}: a file, not a result folder" in err
    assert f"mission-sim analyze {folder}" in err


def test_a_folder_with_no_ledger_says_how_to_finish_an_interrupted_study(tmp_path, capsys):
    empty = tmp_path / "empty"
    (empty / ".parts").mkdir(parents=True)
    code, out, err = analyze(capsys, empty)
    assert code == EXIT_BAD_INPUT
    assert "not a result folder" in err and "--resume" in err


def test_a_header_only_ledger(folder, capsys):
    ledger = folder / "ledger.csv"
    ledger.write_text(ledger.read_text().splitlines(keepends=True)[0])
    code, out, err = analyze(capsys, folder)
    assert code == EXIT_BAD_INPUT
    assert f"{ledger}:2: the ledger has a header but no rows" in err
    assert not (folder / "summary.csv").exists() and out == ""


def test_a_ledger_without_regret(folder, capsys):
    write_study(folder, make_ledger(runs=3, events=12).drop(columns=["regret"]))
    code, out, err = analyze(capsys, folder)
    assert code == EXIT_BAD_INPUT
    assert f"{folder / 'ledger.csv'}:1: the header lacks the column(s) regret" in err


def test_a_name_with_a_comma_is_refused_and_nothing_is_written(folder, capsys):
    assert analyze(capsys, folder)[0] == 0
    summary = (folder / "summary.csv").read_bytes()
    ledger = folder / "ledger.csv"
    lines = ledger.read_text().splitlines(keepends=True)
    first = next(i for i, line in enumerate(lines) if ",Hab-1," in line) + 1
    ledger.write_text("".join(line.replace(",Hab-1,", ",Hab,1,") for line in lines))
    code, out, err = analyze(capsys, folder)
    assert code == EXIT_BAD_INPUT and out == ""
    assert f"{ledger}:{first}: 27 fields, but the header has 26" in err
    assert (folder / "summary.csv").read_bytes() == summary
    assert not (folder / SUMMARY_BESIDE).exists()


def test_a_truncated_compressed_ledger(folder, capsys):
    data = gzip.compress((folder / "ledger.csv").read_bytes(), mtime=0)
    (folder / "ledger.csv").unlink()
    (folder / "ledger.csv.gz").write_bytes(data[: len(data) * 2 // 3])
    code, out, err = analyze(capsys, folder)
    assert code == EXIT_BAD_INPUT
    assert "ledger.csv.gz:" in err and "cut short" in err


def test_unreadable_bytes(folder, capsys):
    ledger = folder / "ledger.csv"
    data = ledger.read_bytes()
    cut = data.index(b"\n", len(data) // 2) + 1
    ledger.write_bytes(data[:cut] + bytes(range(128, 256)) + b"\n" + data[cut:])
    code, out, err = analyze(capsys, folder)
    assert code == EXIT_BAD_INPUT
    line = data[:cut].count(b"\n") + 1
    assert f"{ledger}:{line}: bytes that are not UTF-8 text" in err


@pytest.mark.slow
def test_the_studys_summary_is_not_replaced_by_other_contents(folder, capsys):
    assert analyze(capsys, folder)[0] == 0  # no summary.csv yet: written
    recomputed = (folder / "summary.csv").read_text()
    # the study's own summary says something else (another version, a hand edit)
    own = recomputed.replace("random", "random_v1")
    (folder / "summary.csv").write_text(own)
    code, out, err = analyze(capsys, folder)
    assert code == 0
    assert (folder / "summary.csv").read_text() == own
    assert (folder / SUMMARY_BESIDE).read_text() == recomputed
    assert "differs" in err and "--overwrite" in err
    # asked for, it is replaced
    assert main(["analyze", str(folder), "--no-figures", "--overwrite"]) == 0
    assert (folder / "summary.csv").read_text() == recomputed


@pytest.mark.slow
def test_a_summary_that_agrees_is_left_untouched(folder, capsys):
    assert analyze(capsys, folder)[0] == 0
    path = folder / "summary.csv"
    # the same numbers written another way: a rewrite would change the bytes
    path.write_text(path.read_text().replace("\n", "\r\n"))
    before = path.read_bytes()
    stamp = path.stat().st_mtime_ns
    assert analyze(capsys, folder)[0] == 0
    assert path.read_bytes() == before and path.stat().st_mtime_ns == stamp
    assert not (folder / SUMMARY_BESIDE).exists()


@pytest.mark.slow
def test_a_refused_ledger_exits_2_in_a_real_process(folder):
    ledger = folder / "ledger.csv"
    ledger.write_text(ledger.read_text().replace(",Hab-1,", ",Hab,1,"))
    done = subprocess.run(
        [sys.executable, "-m", "mission.cli", "analyze", str(folder), "--no-figures"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == EXIT_BAD_INPUT
    assert done.stderr.startswith(f"{ledger}:") and "27 fields" in done.stderr
    assert "Traceback" not in done.stderr and done.stdout == ""


def test_a_summary_csv_that_is_not_a_table_is_kept_and_the_summary_goes_beside_it(folder, capsys):
    (folder / "summary.csv").write_bytes(b'\x00\xff"unclosed\n')
    code, out, err = analyze(capsys, folder)
    assert code == 0 and "differs" in err
    assert (folder / "summary.csv").read_bytes() == b'\x00\xff"unclosed\n'
    assert (folder / SUMMARY_BESIDE).read_text().startswith("policy,runs,")


def test_a_bad_cell_of_a_sweep_is_named(tmp_path, capsys):
    sweep, index = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), runs=2, events=20)
    ledger = sweep / index["cell"].iloc[1] / "ledger.csv"
    lines = ledger.read_text().splitlines(keepends=True)
    del lines[7]  # event 6 of run 0's first policy
    ledger.write_text("".join(lines))
    code, out, err = analyze(capsys, sweep)
    assert code == EXIT_BAD_INPUT and out == ""
    assert f"{ledger}:8: event 7 of run 0, policy random: expected event 6" in err
    assert not (sweep / "summary.csv").exists()
