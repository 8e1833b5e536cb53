"""Nothing is written through a symbolic link inside a result folder (issue 28 item 1).

A planted ``.lock``, ``figures/``, ``parts/`` or ``report.html`` link is refused with a
message naming it, and its target is left exactly as it was; ``output.dir`` (or the
default ``results/NAME``) must resolve inside the current folder. The result folder
itself may be a link: the user chose it with ``--out``.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import yaml

from ledger.contract import LOCK_FILE, PARTS_DIR, REPORT_FILE
from ledger.files import atomic_write
from ledger.links import LinkRefused, leaves_folder, refuse_link_write
from mission.cli import main
from mission.study import StudyError, lock_folder

TINY = {
    "name": "linked",
    "actors": {"crew": 1, "ground": 1},
    "clock": {"duration_days": 0.05},
    "policies": ["random", "informed_static"],
    "runs": 2,
    "seed": 3,
}


def _scenario(folder: Path, **over) -> Path:
    path = folder / "s.yaml"
    path.write_text(yaml.safe_dump({**TINY, **over}, sort_keys=False))
    return path


@pytest.fixture(scope="module")
def result(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("linked")
    out = root / "out"
    assert main([str(_scenario(root)), "--out", str(out), "--jobs", "1", "--no-figures"]) == 0
    return out


def _copy(result: Path, tmp_path: Path) -> Path:
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(result, copy, symlinks=True)
    return copy


def _bait(tmp_path: Path) -> Path:
    target = tmp_path / "victim.txt"
    target.write_text("precious\n")
    return target


def test_a_lock_file_link_is_refused_and_its_target_untouched(result, tmp_path, capsys):
    copy = _copy(result, tmp_path)
    victim = _bait(tmp_path)
    (copy / LOCK_FILE).unlink(missing_ok=True)
    (copy / LOCK_FILE).symlink_to(victim)
    assert main(["analyze", str(copy), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{copy / LOCK_FILE}: is a symbolic link (to {victim}) inside the result folder" in err
    assert "Traceback" not in err
    assert victim.read_text() == "precious\n"


def test_a_figures_link_is_refused_and_its_target_stays_empty(result, tmp_path, capsys):
    copy = _copy(result, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (copy / "figures").symlink_to(elsewhere, target_is_directory=True)
    assert main(["analyze", str(copy)]) == 2
    err = capsys.readouterr().err
    assert f"{copy / 'figures'}: is a symbolic link (to {elsewhere})" in err
    assert list(elsewhere.iterdir()) == []


def test_a_report_link_is_refused_by_the_writer_itself(result, tmp_path):
    # past the start-up check (a link planted while a command runs): the writer refuses
    copy = _copy(result, tmp_path)
    victim = _bait(tmp_path)
    (copy / REPORT_FILE).unlink(missing_ok=True)
    (copy / REPORT_FILE).symlink_to(victim)
    from analysis.html_report import write_atomic

    with pytest.raises(LinkRefused, match="is a symbolic link"):
        write_atomic(copy / REPORT_FILE, "<html></html>")
    assert victim.read_text() == "precious\n"
    assert (copy / REPORT_FILE).is_symlink()


def test_a_part_through_a_parts_link_is_refused_where_workers_write(result, tmp_path):
    # Dask workers commit their parts with atomic_write, in processes that never
    # ran the folder's start-up check
    copy = _copy(result, tmp_path)
    elsewhere = tmp_path / "parts_elsewhere"
    elsewhere.mkdir()
    (copy / PARTS_DIR).symlink_to(elsewhere, target_is_directory=True)
    with pytest.raises(LinkRefused) as info:
        atomic_write(copy / PARTS_DIR / "sub" / "run-0.csv", "x\n")
    assert str(copy / PARTS_DIR) in info.value.strerror
    assert list(elsewhere.iterdir()) == []


def test_a_run_into_a_folder_holding_a_link_is_refused_before_any_run(result, tmp_path, capsys):
    copy = _copy(result, tmp_path)
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (copy / "figures").symlink_to(elsewhere, target_is_directory=True)
    before = (copy / "ledger.csv").read_bytes()
    path = _scenario(tmp_path)
    assert main([str(path), "--out", str(copy), "--force", "--no-figures"]) == 2
    assert "is a symbolic link" in capsys.readouterr().err
    assert (copy / "ledger.csv").read_bytes() == before
    with pytest.raises(StudyError, match="figures: is a symbolic link"):
        lock_folder(copy)


def test_out_itself_may_be_a_link(tmp_path):
    real = tmp_path / "real"
    real.mkdir()
    link = tmp_path / "link"
    link.symlink_to(real, target_is_directory=True)
    path = _scenario(tmp_path)
    assert main([str(path), "--out", str(link), "--jobs", "1", "--no-figures"]) == 0
    assert (real / "ledger.csv").is_file()


@pytest.mark.parametrize("where", ["output_dir", "default"])
def test_a_scenario_folder_through_a_link_out_of_the_current_folder_is_refused(
    tmp_path, monkeypatch, capsys, where
):
    work = tmp_path / "work"
    work.mkdir()
    outside = tmp_path / "outside"
    outside.mkdir()
    link = "results_link" if where == "output_dir" else "results"
    (work / link).symlink_to(outside, target_is_directory=True)
    monkeypatch.chdir(work)
    over = {"output": {"dir": "results_link/x"}} if where == "output_dir" else {}
    path = _scenario(work, **over)
    assert main([str(path), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{link} is a symbolic link to {outside}, outside the current folder" in err
    assert list(outside.iterdir()) == []


def test_a_link_that_stays_inside_the_current_folder_is_followed(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real", target_is_directory=True)
    assert leaves_folder(Path("alias/x"), tmp_path) is None
    assert "outside the current folder" in leaves_folder(Path("../x"), tmp_path)


def test_outside_a_result_folder_only_the_file_itself_is_checked(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "alias").symlink_to(tmp_path / "real", target_is_directory=True)
    refuse_link_write(tmp_path / "alias" / "file.txt")  # a user's own link: fine
    (tmp_path / "real" / "file.txt").symlink_to(tmp_path / "nowhere")
    with pytest.raises(LinkRefused):
        refuse_link_write(tmp_path / "alias" / "file.txt")
    assert os.path.lexists(tmp_path / "real" / "file.txt")
