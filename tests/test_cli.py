"""The command line as a user meets it: run, outputs, analyze, policies, schema."""

from __future__ import annotations

import json
import signal

import pandas as pd
import pytest
import yaml

from mission.cli import main

SCENARIO = {
    "name": "cli_small",
    "actors": {"crew": 2, "ground": 2},
    "clock": {"duration_days": 0.2},
    "policies": [{"name": "random"}, {"name": "informed_static"}, {"name": "linucb_hybrid"}],
    "runs": 3,
    "seed": 11,
    "analysis": {"crossover_policy": "random", "crossover_reference": "informed_static", "z": 2.0},
}


def _write(tmp_path, data=SCENARIO):
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


@pytest.mark.slow
def test_run_writes_ledger_summary_resolved_scenario_and_figures(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(_write(tmp_path)), "--out", str(out), "--jobs", "1"]) == 0
    printed = capsys.readouterr().out
    ledger = pd.read_csv(out / "ledger.csv")
    assert len(ledger) == 3 * 3 * ledger["event"].nunique()
    summary = pd.read_csv(out / "summary.csv")
    assert list(summary["policy"]) == ["random", "informed_static", "linucb_hybrid"]
    # the table printed names each policy and the analysis block's crossover pair
    for name in ("random", "informed_static", "linucb_hybrid"):
        assert name in printed
    assert "random" in printed.split("Crossover")[-1]
    assert list((out / "figures").glob("*.png"))
    # the resolved scenario repeats the study exactly
    again = tmp_path / "again"
    assert main([str(out / "scenario.resolved.yaml"), "--out", str(again), "--jobs", "2"]) == 0
    assert (again / "ledger.csv").read_bytes() == (out / "ledger.csv").read_bytes()


@pytest.mark.slow
def test_analyze_reproduces_the_summary_the_run_wrote(tmp_path, capsys):
    out = tmp_path / "out"
    assert main([str(_write(tmp_path)), "--out", str(out), "--no-figures"]) == 0
    first = (out / "summary.csv").read_text()
    capsys.readouterr()
    assert main(["analyze", str(out), "--no-figures"]) == 0
    assert (out / "summary.csv").read_text() == first
    assert "ANOVA" in capsys.readouterr().out


@pytest.mark.slow
def test_runs_and_seed_options_override_the_file(tmp_path):
    out = tmp_path / "out"
    assert (
        main(
            [str(_write(tmp_path)), "--out", str(out), "--runs", "2", "--seed", "5", "--no-figures"]
        )
        == 0
    )
    resolved = yaml.safe_load((out / "scenario.resolved.yaml").read_text())
    assert resolved["runs"] == 2 and resolved["seed"] == 5
    assert sorted(pd.read_csv(out / "ledger.csv")["run"].unique()) == [0, 1]


def test_policies_and_schema(capsys):
    assert main(["policies"]) == 0
    listed = capsys.readouterr().out
    for name in ("linucb_hybrid", "klempucb", "alpha", "informed_static"):
        assert name in listed
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert "actors" in schema["properties"] and "policies" in schema["properties"]


@pytest.mark.slow
def test_ctrl_c_during_the_analysis_still_leaves_the_whole_ledger(tmp_path, capsys, monkeypatch):
    from mission import cli

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(cli.analyze, "analyze_folder", interrupted)
    out = tmp_path / "out"
    assert main([str(_write(tmp_path)), "--out", str(out), "--jobs", "2"]) == 130
    err = capsys.readouterr().err
    assert "interrupted during the analysis" in err and f"mission-sim analyze {out}" in err
    ledger = pd.read_csv(out / "ledger.csv")  # joined in the background, finished anyway
    assert sorted(ledger["run"].unique()) == [0, 1, 2]
    assert not (out / ".parts").exists()
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # restored


def test_a_ledger_its_own_analysis_refuses_ends_the_run_with_a_message(
    tmp_path, capsys, monkeypatch
):
    # a sweep's cells are read back from disk and checked; a refusal there used to
    # end `mission-sim run` in a traceback
    from ledger.checked import LedgerError
    from mission import cli

    def refused(folder, *args, **kwargs):
        raise LedgerError(folder / "ledger.csv", 7, "a line with 27 fields (the header has 26)")

    monkeypatch.setattr(cli.analyze, "analyze_folder", refused)
    out = tmp_path / "out"
    assert main([str(_write(tmp_path)), "--out", str(out), "--no-figures"]) == 1
    err = capsys.readouterr().err
    assert f"{out / 'ledger.csv'}:7: a line with 27 fields" in err
    assert "no results are reported" in err and "Traceback" not in err


def test_the_statistics_are_imported_once_the_first_run_is_in(monkeypatch):
    # the import must wait for the first run from the workers (the first call comes
    # before any pool has forked its workers) and happen once
    from mission.cli import run

    imported, updates = [], []
    monkeypatch.setattr(run.importlib, "import_module", imported.append)
    on_progress = run._statistics_imported_meanwhile(lambda d, t: updates.append((d, t)))
    on_progress(3, 10)  # resumed runs, before the workers exist
    assert imported == []
    on_progress(3, 10)
    assert imported == []
    on_progress(4, 10)
    on_progress(5, 10)
    assert imported == list(run._STATISTICS)
    assert updates == [(3, 10), (3, 10), (4, 10), (5, 10)]
    silent = run._statistics_imported_meanwhile(None)  # no progress bar (not a terminal)
    silent(0, 2)
    silent(1, 2)
    assert imported == list(run._STATISTICS) * 2


def test_the_command_names_known_before_the_parser_are_the_parsers():
    from mission.cli import COMMANDS, DRAWING_COMMANDS, _parser_and_handlers

    parser, handlers = _parser_and_handlers()
    assert sorted(COMMANDS) == sorted(handlers)
    sub = next(a for a in parser._actions if a.dest == "command")
    for name in DRAWING_COMMANDS:
        options = {o for a in sub.choices[name]._actions for o in a.option_strings}
        assert "--no-figures" in options, name


@pytest.mark.parametrize(
    ("argv", "expected"),
    [
        (["scenarios/mars_sol.yaml", "--runs", "5"], True),
        (["run", "scenarios/mars_sol.yaml"], True),
        (["--resume", "--out", "results/x"], True),
        (["resume", "results/x"], True),
        (["analyze", "results/x"], True),
        (["scenarios/mars_sol.yaml", "--no-figures"], False),
        (["analyze", "results/x", "--no-figures"], False),
        (["validate", "scenarios/mars_sol.yaml"], False),
        (["compare", "a", "b"], False),
        (["policies"], False),
        (["--version"], False),
        (["run", "--help"], False),
        ([], False),
    ],
)
def test_which_command_lines_start_the_figure_workers_first(argv, expected):
    from mission.cli import draws_figures

    assert draws_figures(argv) is expected


@pytest.mark.slow
def test_the_figure_workers_start_before_the_simulator_is_imported(tmp_path):
    # in a fresh interpreter: this one has imported everything already
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import analysis.figure_files as ff\n"
        "seen = []\n"
        "ff._start_forkserver = lambda: seen.append('mission.config' in sys.modules)\n"
        "ff._worker_count = lambda: 2\n"
        "from mission.cli import main\n"
        "assert 'mission.config' not in sys.modules and 'pandas' in sys.modules\n"
        "codes = [main([sys.argv[1]])]\n"
        "first = list(seen)\n"
        "codes += [main([sys.argv[1], '--no-figures']), main(['validate', sys.argv[1]])]\n"
        "print(first, seen, codes)\n"
    )
    missing = str(tmp_path / "missing.yaml")
    done = subprocess.run(
        [sys.executable, "-c", code, missing], capture_output=True, text=True, check=True
    )
    # started for the run that draws, before mission.config was imported; not again
    assert done.stdout.split("\n")[-2] == "[False] [False] [2, 2, 2]"
