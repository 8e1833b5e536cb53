"""``analyze`` refuses a ledger it cannot trust, naming the file and the first bad line.

Each test damages a small valid ledger the way a user, an old version or a crash
would, and checks the refusal: the line (1-based, as an editor numbers it, header
= line 1) worked out from how the file was built, and what was wrong.
"""

from __future__ import annotations

import gzip

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from analysis import digest as digest_module
from analysis.digest import read_digest
from ledger.checked import LedgerError, read_checked_chunks

try:
    from analysis_fixtures import make_ledger, write_ledger
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import make_ledger, write_ledger

POLICIES = ("random", "informed_static", "linucb_hybrid")
RUNS, EVENTS = 3, 8  # 9 blocks of 8 rows: lines 2..73


def resolved(runs: int = RUNS, policies=POLICIES, mode: str = "periodic") -> str:
    listed = "\n".join(f"- {{name: {p}, label: null}}" for p in policies)
    return f"name: synthetic\nfailures: {{mode: {mode}}}\npolicies:\n{listed}\nruns: {runs}\n"


def study(tmp_path, text: str | None = None, yaml: str | None = None, name: str = "ledger.csv"):
    """A study folder whose ledger is ``text`` (default: a valid one)."""
    folder = tmp_path / "study"
    folder.mkdir(exist_ok=True)
    if text is None:
        text = good_text(tmp_path)
    data = text.encode() if isinstance(text, str) else text
    (folder / name).write_bytes(gzip.compress(data, mtime=0) if name.endswith(".gz") else data)
    (folder / "scenario.resolved.yaml").write_text(resolved() if yaml is None else yaml)
    return folder


def good_text(tmp_path) -> str:
    path = write_ledger(
        make_ledger(runs=RUNS, events=EVENTS, policies=POLICIES), tmp_path / "g.csv"
    )
    return path.read_text()


def refusal(folder) -> LedgerError:
    with pytest.raises(LedgerError) as caught:
        read_digest(folder)
    return caught.value


def lines_of(tmp_path) -> list[str]:
    return good_text(tmp_path).splitlines(keepends=True)


# --------------------------------------------------------------------------- fields


def test_a_name_with_a_comma_is_refused_at_its_first_line(tmp_path):
    # today: 27 fields under a 26-field header, read as shifted columns, exit 0
    lines = lines_of(tmp_path)
    first = next(i for i, line in enumerate(lines) if ",Hab-1," in line)
    lines = [line.replace(",Hab-1,", ",Hab,1,") for line in lines]
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == first + 1
    assert "27 fields, but the header has 26" in str(error)
    assert str(error).startswith(f"{tmp_path / 'study' / 'ledger.csv'}:{first + 1}: ")


def test_a_comma_in_a_column_the_analysis_does_not_read_is_refused_too(tmp_path):
    # oracle_actor comes after every column the statistics read but the last, and the
    # shifted values still look right: only the count of fields can see this one
    lines = lines_of(tmp_path)
    fields = lines[41].split(",")
    fields[16] = "Earth,1"
    lines[41] = ",".join(fields)
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == 42 and "27 fields" in error.message


@pytest.mark.parametrize(
    "damage, line, words",
    [
        (lambda ls: ls.__setitem__(9, ls[9].rsplit(",", 3)[0] + "\n"), 10, "23 fields"),
        (lambda ls: ls.insert(20, "\n"), 21, "blank line"),
        (lambda ls: ls.__setitem__(-1, ls[-1].rstrip("\n")), 73, "no end of line"),
        (lambda ls: ls.__setitem__(-1, ls[-1][:50]), 73, "no end of line"),
        (lambda ls: ls.__setitem__(30, ls[30].replace(",R1,", ',"R1",')), 31, "quoted"),
        (lambda ls: ls.__setitem__(12, ls[12][:-1] + "\0\n"), 13, "NUL"),
    ],
    ids=["short-line", "blank-line", "no-final-newline", "cut-mid-line", "quoted", "nul"],
)
def test_damaged_lines_are_refused_at_their_line(tmp_path, damage, line, words):
    lines = lines_of(tmp_path)
    damage(lines)
    error = refusal(study(tmp_path, "".join(lines)))
    assert (error.line, words in error.message) == (line, True), str(error)


def test_bytes_that_are_not_text_are_refused(tmp_path):
    data = good_text(tmp_path).encode()
    cut = data.index(b"\n", 500) + 1  # the start of some line
    line = data[:cut].count(b"\n") + 1
    error = refusal(study(tmp_path, data[:cut] + b"\xff\xfe\x00garbage\n" + data[cut:]))
    assert error.line == line and "not UTF-8" in error.message


def test_a_truncated_compressed_ledger_is_refused(tmp_path):
    folder = study(tmp_path, name="ledger.csv.gz")
    whole = read_digest(folder).runs
    assert len(whole) == RUNS * len(POLICIES)
    data = (folder / "ledger.csv.gz").read_bytes()
    (folder / "ledger.csv.gz").write_bytes(data[: len(data) // 2])
    assert "cut short" in refusal(folder).message
    (folder / "ledger.csv.gz").write_bytes(b"not gzip at all\n")
    assert refusal(folder).line == 1


def test_the_first_of_two_problems_is_named(tmp_path):
    # a value problem (NaN regret) early and a field problem late, and the reverse:
    # the streaming pass sees the later one first in neither order
    lines = lines_of(tmp_path)
    nan = lines[5].split(",")
    nan[18] = "nan"
    comma = lines[60].replace(",Hab-1,", ",Hab,1,").replace(",EVA-1,", ",EVA,1,")
    comma = comma if comma != lines[60] else lines[60].replace(",R1,", ",R,1,")
    early = [*lines[:5], ",".join(nan), *lines[6:60], comma, *lines[61:]]
    assert refusal(study(tmp_path, "".join(early))).line == 6
    late = [*lines[:5], comma, *lines[6:60], ",".join(nan), *lines[61:]]
    error = refusal(study(tmp_path, "".join(late)))
    assert error.line == 6 and "27 fields" in error.message


@given(
    st.lists(
        st.tuples(st.integers(1, 72), st.sampled_from(["add", "drop"]), st.integers(0, 200)),
        min_size=1,
        max_size=3,
        unique_by=lambda damage: damage[0],  # one damage per line: two could cancel
    )
)
@settings(
    max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@pytest.mark.slow
def test_any_line_with_another_count_of_fields_is_found(tmp_path, damages):
    # adding or removing commas on up to three lines: the first damaged line is named,
    # whatever the lines' order and whether the damages cancel in the comma count
    lines = lines_of(tmp_path)
    for index, how, where in damages:
        text = lines[index].rstrip("\n")
        commas = [i for i, ch in enumerate(text) if ch == ","]
        if how == "add":
            at = where % (len(text) + 1)
            text = text[:at] + "," + text[at:]
        else:
            at = commas[where % len(commas)]
            text = text[:at] + text[at + 1 :]
        lines[index] = text + "\n"
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == min(index for index, _, _ in damages) + 1, str(error)


# --------------------------------------------------------------------------- header


def test_a_header_only_ledger_is_refused(tmp_path):
    header = lines_of(tmp_path)[0]
    error = refusal(study(tmp_path, header))
    assert error.line == 2 and "no rows" in error.message
    assert refusal(study(tmp_path, "")).line == 1


@pytest.mark.parametrize("column", ["regret", "reward", "policy", "oracle_actor"])
def test_a_ledger_without_a_documented_column_is_refused(tmp_path, column):
    ledger = make_ledger(runs=2, events=5, policies=POLICIES).drop(columns=[column])
    path = write_ledger(ledger, tmp_path / "l.csv")
    error = refusal(study(tmp_path, path.read_text()))
    assert error.line == 1 and f"lacks the column(s) {column}" in error.message


def test_a_task_mode_ledger_needs_the_task_columns(tmp_path):
    error = refusal(study(tmp_path, yaml=resolved(mode="tasks")))
    assert error.line == 1 and "request_hours" in error.message


def test_a_repeated_column_name_is_refused(tmp_path):
    lines = lines_of(tmp_path)
    lines[0] = lines[0].replace("tick", "hours")
    assert "appears twice" in refusal(study(tmp_path, "".join(lines))).message


# --------------------------------------------------------------------------- values


@pytest.mark.parametrize(
    "column, value, words",
    [
        ("regret", "nan", "regret is nan"),
        ("regret", "inf", "regret is inf"),
        ("reward", "-inf", "reward is -inf"),
        ("regret", "", "regret is nan"),
        ("regret", "-0.5", "never negative"),
        ("cum_regret", "nan", "cum_regret is nan"),
        ("asleep", "sometimes", "expected True or False"),
        ("event", "x", "expected a whole number"),
        ("run", "", "expected a whole number"),
        ("regret", "0.1.2", "expected a number"),
    ],
)
def test_bad_numbers_are_refused_at_their_line(tmp_path, column, value, words):
    lines = lines_of(tmp_path)
    header = lines[0].rstrip("\n").split(",")
    fields = lines[33].rstrip("\n").split(",")
    fields[header.index(column)] = value
    lines[33] = ",".join(fields) + "\n"
    error = refusal(study(tmp_path, "".join(lines)))
    assert (error.line, words in error.message) == (34, True), str(error)


def test_a_regret_below_zero_is_refused_beyond_rounding(tmp_path):
    lines = lines_of(tmp_path)
    header = lines[0].rstrip("\n").split(",")
    for value, refused in (("-1e-12", False), ("-1e-6", True)):
        fields = lines[33].rstrip("\n").split(",")
        fields[header.index("regret")] = value
        changed = [*lines[:33], ",".join(fields) + "\n", *lines[34:]]
        folder = study(tmp_path, "".join(changed))
        if refused:
            assert refusal(folder).line == 34
        else:
            assert len(read_digest(folder).runs) == RUNS * len(POLICIES)


# --------------------------------------------------------------------------- structure


def block_line(run: int, policy: int, event: int = 0) -> int:
    """The line of an event in the valid ledger (header = line 1)."""
    return 2 + (run * len(POLICIES) + policy) * EVENTS + event


def test_a_lost_row_is_refused_at_the_gap(tmp_path):
    lines = lines_of(tmp_path)
    del lines[block_line(1, 1, 3) - 1]
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == block_line(1, 1, 3) and "expected event 3" in error.message


def test_a_block_cut_short_at_its_end_is_refused_in_study_mode(tmp_path):
    # the last event of run 1's second policy is lost: every event is still in order
    lines = lines_of(tmp_path)
    del lines[block_line(1, 1, EVENTS - 1) - 1]
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == block_line(1, 1, EVENTS - 1) and "has 7 events" in error.message


def test_a_task_mode_ledger_may_have_other_counts_per_policy(tmp_path):
    ledger = make_ledger(runs=RUNS, events=EVENTS, policies=POLICIES)
    for column in ("request_hours", "start_hours", "end_hours", "wait_hours", "help_hours"):
        ledger[column] = ledger["hours"]
    ledger["delay_hours"] = 0.0
    keep = ~((ledger["policy"] == "random") & (ledger["event"] >= 5))  # random: 5 events
    text = write_ledger(ledger[keep], tmp_path / "t.csv").read_text()
    folder = study(tmp_path, text, yaml=resolved(mode="tasks"))
    runs = read_digest(folder).runs
    assert sorted(runs.groupby("policy", observed=True)["events"].first()) == [5, 8, 8]
    # the same ledger in study mode is refused
    (folder / "scenario.resolved.yaml").write_text(resolved())
    assert "policy random has 5 (in study mode" in refusal(folder).message
    # and in task mode the events of each run and policy are still 0..n-1 in order
    lines = text.splitlines(keepends=True)
    del lines[3]
    (folder / "ledger.csv").write_text("".join(lines))
    (folder / "scenario.resolved.yaml").write_text(resolved(mode="tasks"))
    assert refusal(folder).line == 4


def test_a_run_copied_over_another_is_refused(tmp_path):
    # run 2's rows replaced by run 1's (a part copied over another run's file)
    lines = lines_of(tmp_path)
    run1 = lines[block_line(1, 0) - 1 : block_line(2, 0) - 1]
    lines[block_line(2, 0) - 1 :] = run1
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == block_line(2, 0) and "rows repeated" in error.message


def test_runs_and_policies_the_scenario_does_not_have_are_refused(tmp_path):
    error = refusal(study(tmp_path, yaml=resolved(runs=2)))
    assert error.line == block_line(2, 0) and "run 2 is not a run of this study" in error.message
    error = refusal(study(tmp_path, yaml=resolved(policies=("random", "linucb_hybrid"))))
    assert error.line == block_line(0, 1) and "'informed_static' is not one of" in error.message


def test_missing_runs_are_refused_unless_failed_runs_lists_them(tmp_path):
    lines = lines_of(tmp_path)
    without_last = "".join(lines[: block_line(2, 0) - 1])  # cut at a run boundary
    folder = study(tmp_path, without_last)
    error = refusal(folder)
    assert error.line == block_line(2, 0) and "run(s) 2 missing" in error.message
    (folder / "failed_runs.csv").write_text('run,error\n2,"ValueError: boom"\n')
    assert len(read_digest(folder).runs) == 2 * len(POLICIES)
    without_middle = "".join(lines[: block_line(1, 0) - 1] + lines[block_line(2, 0) - 1 :])
    (folder / "failed_runs.csv").unlink()
    folder = study(tmp_path, without_middle)
    error = refusal(folder)
    assert error.line == block_line(1, 0) and "run 2 follows run 0" in error.message


def test_a_run_without_one_policy_is_refused(tmp_path):
    lines = lines_of(tmp_path)
    del lines[block_line(1, 2) - 1 : block_line(2, 0) - 1]  # run 1's linucb_hybrid rows
    error = refusal(study(tmp_path, "".join(lines)))
    assert error.line == block_line(1, 2) and "no rows of policy linucb_hybrid" in error.message


def test_without_a_scenario_file_the_first_run_sets_the_policies(tmp_path):
    lines = lines_of(tmp_path)
    read_digest(study(tmp_path, "".join(lines), yaml="name: hand-made\n"))
    lines[block_line(2, 1) - 1 : block_line(2, 2) - 1] = [
        line.replace("informed_static", "other")
        for line in lines[block_line(2, 1) - 1 : block_line(2, 2) - 1]
    ]
    error = refusal(study(tmp_path, "".join(lines), yaml="name: hand-made\n"))
    assert error.line == block_line(2, 1) and "the first run's policies" in error.message


@pytest.mark.parametrize("chunk_rows", [1, 7, 8, 500_000])
@pytest.mark.slow
def test_checks_across_chunk_boundaries(tmp_path, monkeypatch, chunk_rows):
    # chunks of 1, 7 and 8 rows cut blocks anywhere: the same problem, the same line
    monkeypatch.setattr(digest_module, "_CHUNK_ROWS", chunk_rows)
    lines = lines_of(tmp_path)
    del lines[block_line(1, 1, EVENTS - 1) - 1]
    assert refusal(study(tmp_path, "".join(lines))).line == block_line(1, 1, EVENTS - 1)
    good = list(read_checked_chunks(study(tmp_path), rows=chunk_rows))
    assert sum(len(c) for c in good) == RUNS * len(POLICIES) * EVENTS
    assert np.array_equal(np.concatenate([c["event"] for c in good])[:EVENTS], np.arange(EVENTS))
