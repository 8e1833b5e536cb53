"""The CLI's conventions (issue 32 item 5): no abbreviated options, a suggestion for an
unknown one, and the run options in the top-level help."""

from __future__ import annotations

import pytest

from mission.cli import build_parser, main


@pytest.mark.parametrize(
    ("argv", "said"),
    [
        # taken as --runs 5 before: an abbreviation runs a study its user did not ask for
        (["s.yaml", "--run", "5"], "unrecognized option --run (did you mean --runs?)"),
        (["s.yaml", "--jobz", "3"], "unrecognized option --jobz (did you mean --jobs?)"),
        (["s.yaml", "--no-fig"], "unrecognized option --no-fig (did you mean --no-figures?)"),
        (["analyze", "x", "--no-figure"], "--no-figure (did you mean --no-figures?)"),
        (["validate", "s.yaml", "--strictly"], "unrecognized option --strictly"),
    ],
)
def test_an_unknown_or_abbreviated_option_is_refused_with_the_one_meant(
    argv, said, tmp_path, capsys, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert said in err and "usage: mission-sim" in err
    assert "unrecognized argument" not in err  # the option's value is not a second fault
    assert list(tmp_path.iterdir()) == []  # refused before anything is read or written


def test_every_command_refuses_abbreviations():
    parser = build_parser()
    assert not parser.allow_abbrev
    assert all(not p.allow_abbrev for p in parser.commands.values())


def test_the_top_level_help_shows_the_run_options(capsys):
    with pytest.raises(SystemExit) as done:
        main(["--help"])
    assert done.value.code == 0
    text = capsys.readouterr().out
    for option in ("--runs", "--seed", "--out", "--jobs", "--resume", "--no-figures"):
        assert option in text, option
    assert "'run' is the default command" in text
