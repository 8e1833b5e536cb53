"""YAML syntax errors as a scenario author reads them: FILE:LINE:COLUMN and what the
complaint usually means, in the project's words, after PyYAML's own text."""

from __future__ import annotations

from pathlib import Path

import pytest

from mission.cli import main

CASES = {
    # a key indented deeper than its sibling: read as the value's continuation
    "deeper": (
        "name: x\nclock:\n  tick_minutes: 5\n    duration_days: 7\n",
        ":4:18: YAML syntax error: mapping values are not allowed here; a 'key:' where a "
        "value was expected: this line is indented deeper than the key above it, or line 3 "
        "lacks its ':'",
    ),
    "shallower": (
        "name: x\nclock:\n    tick_minutes: 5\n  duration_days: 7\n",
        ":4:3: YAML syntax error: expected <block end>, but found '<block mapping start>' "
        "(while parsing a block mapping, which starts on line 1); the indentation does not match",
    ),
    "list_item": (
        "name: x\npolicies:\n  - name: random\n   alpha: 1\n",
        ":4:4: YAML syntax error: expected <block end>",
    ),
    "tab": (
        "name: x\nclock:\n\ttick_minutes: 5\n",
        ":3:1: YAML syntax error: found character '\\t' that cannot start any token; a tab: "
        "YAML indents with spaces only",
    ),
    "quote": ("name: 'x\nruns: 3\n", ":3:1: YAML syntax error: found unexpected end of stream"),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_yaml_syntax_error_has_line_column_and_hint(case, tmp_path: Path, capsys) -> None:
    text, expected = CASES[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"{path}{expected}"), err
    assert "\n" not in err and "Traceback" not in err
