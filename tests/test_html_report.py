"""report.html: self-contained, escaped, every figure inlined; and a real headless browser."""

from __future__ import annotations

import re

import pandas as pd
import pytest

from analysis import analyze, write_figures
from analysis.html_report import REPORT_FILE, write_report

try:
    from analysis_fixtures import (
        CONTEXTS,
        HUMANS,
        make_ledger,
        make_trace,
        write_study,
        write_value_sweep,
    )
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import (
        CONTEXTS,
        HUMANS,
        make_ledger,
        make_trace,
        write_study,
        write_value_sweep,
    )

HOSTILE = 'description: "<script>alert(1)</script> & <b>bold</b>"\n'


@pytest.fixture
def study(tmp_path):
    folder = write_study(tmp_path / "study", make_ledger(runs=3, events=60))
    resolved = folder / "scenario.resolved.yaml"
    resolved.write_text(resolved.read_text() + HOSTILE)
    return folder


def _report(folder, **kwargs):
    report = analyze(folder)
    write_figures(folder, report=report)
    return write_report(folder, report, **kwargs)


@pytest.mark.slow
def test_the_page_is_self_contained_and_escapes_the_scenario(study):
    (page,) = _report(study)
    assert page == study / REPORT_FILE
    text = page.read_text()
    # no script, no external file: nothing to fetch, nothing to run
    assert "<script" not in text.lower()
    assert not re.search(r"""(src|href)=["']?(https?:|//)""", text)
    assert "<link" not in text and "@import" not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt; &amp; &lt;b&gt;bold&lt;/b&gt;" in text
    # every figure written is inlined once, as an <svg> element, without XML prologue
    svgs = sorted((study / "figures").glob("*.svg"))
    assert text.count("<svg") == len(svgs) >= 6
    assert "<?xml" not in text
    for name in ("Summary", "ANOVA", "Tukey HSD", "Crossover", "Scenario"):
        assert f"<h2>{name}</h2>" in text
    # both ANOVAs, each with its unit of observation, as the printed report has them
    assert "unit = run" in text and "unit = event" in text and "[bold]" not in text
    assert 'name="viewport"' in text  # a phone shows it at its own width


@pytest.mark.slow
def test_a_paired_table_is_shown_when_given_or_found(study):
    paired = pd.DataFrame({"policy": ["<evil>"], "mean_diff": [1.5]})
    text = _report(study, paired=paired)[0].read_text()
    assert "<h2>Paired comparison</h2>" in text and "&lt;evil&gt;" in text
    paired.assign(policy="from_file").to_csv(study / "paired.csv", index=False)
    assert "from_file" in write_report(study, analyze(study))[0].read_text()


@pytest.mark.slow
def test_a_sweep_gets_an_index_linking_each_cells_page(tmp_path):
    # two values of each of two settings: a two-way sweep, four cells (not all twelve)
    folder, index = write_value_sweep(
        tmp_path / "sweep", HUMANS[:2], CONTEXTS[:2], runs=2, events=60
    )
    pages = _report(folder)
    top = folder / REPORT_FILE
    assert pages[-1] == top
    text = top.read_text()
    for cell in index["cell"]:
        assert f'href="{cell}/{REPORT_FILE}"' in text
        sub = (folder / cell / REPORT_FILE).read_text()
        assert f'href="../{REPORT_FILE}"' in sub and "<svg" in sub
        # a cell's summary ranked as a study's is, one card per policy on a phone
        ranks = re.findall(r'<td data-label="#">(\d+)</td>', sub)
        assert ranks == sorted(ranks, key=int) and len(ranks) >= 2


@pytest.mark.slow
def test_the_report_in_headless_chromium(tmp_path):
    try:
        from browser import inspect
    except ImportError:  # tests/ imported as a package
        from tests.browser import inspect

    # with a trace: the run timeline's SVGs are on the page too, in their own boxes
    study = write_study(tmp_path / "traced", make_ledger(runs=3, events=60), make_trace())
    (page,) = _report(study)
    assert 'class="timeline"' in page.read_text()
    # every figure links to its PNG, relative to the page, to zoom into on a phone
    assert 'href="figures/regret_per_event.png"' in page.read_text()
    found = inspect(page, tmp_path / "shots")
    assert found["errors"] == []
    n = len(list((study / "figures").glob("*.svg")))
    for size, boxes in found["boxes"].items():
        assert len(boxes) == n, size
        assert all(w > 0 and h > 0 for w, h in boxes), (size, boxes)
        # no sideways scrolling of the page itself (wide tables scroll in their box)
        assert found["overflow"][size] <= 0, size
    # every figure fits the window's width: no box to scroll, no legend cut off
    assert max(w for w, _ in found["boxes"]["phone"]) <= 390
    assert max(w for w, _ in found["boxes"]["laptop"]) <= 1366
    # the summary's and paired table's numbers are on screen at 390 px, unscrolled
    for size, width in (("phone", 390), ("laptop", 1366)):
        assert found["cells"][size] and max(found["cells"][size]) <= width, size
    assert all(p.stat().st_size > 10_000 for p in found["shots"])


def test_the_page_ranks_both_tables_by_the_primary_metric_and_explains_the_letters(study):
    report = analyze(study)
    (page,) = write_report(study, report)
    text = page.read_text()
    ranked = report.summary.sort_values("rank")["policy"].astype(str).tolist()
    assert ranked != report.summary["policy"].astype(str).tolist() or len(ranked) < 2
    summary, paired = text.split("<h2>Paired comparison")[:2]
    summary = summary.split("<h2>Summary</h2>")[1]

    def order(part):
        cells = re.findall(r'<td class="name" data-label="policy">([^<]*)</td>', part)
        return list(dict.fromkeys(cells))  # the paired table has a row per metric

    assert order(summary) == ranked
    # the paired table: every policy but the reference, in the same order
    assert order(paired) == [p for p in ranked if p in order(paired)]
    assert len(order(paired)) == len(ranked) - 1
    assert "policies sharing a letter do not differ" in text
    assert 'data-label="Tukey"' in text and 'data-label="reward/event"' in text
    # one way to write numbers: no exponent for a number of a thousand or more
    assert not re.search(r">-?\d\.\d+e\+\d+<", text)


@pytest.mark.parametrize(
    ("primary", "lead"),
    [
        ("tasks_completed", ["tasks_per_run", "tasks_ci_low", "tasks_ci_high"]),
        ("reward", ["reward/run"]),
    ],
)
def test_the_primary_metric_stands_next_to_the_policy(primary, lead):
    from types import SimpleNamespace

    from analysis.html_report import summary_view
    from analysis.primary import METRICS, Primary

    summary = pd.DataFrame(
        {
            "policy": ["a", "b"],
            "runs": [2, 2],
            "final_cum_regret": [5.0, 1.0],
            "rank": [1, 2],
            "tasks_per_run": [9.0, 7.0],
            "tasks_ci_low": [8.0, 6.0],
            "tasks_ci_high": [10.0, 8.0],
        }
    )
    runs = pd.DataFrame(
        {
            "policy": ["a", "a", "b", "b"],
            "tasks_completed": [8, 10, 6, 8],
            "total_reward": [3.0, 5.0, 1.0, 1.0],
        }
    )
    report = SimpleNamespace(
        summary=summary,
        letters={"a": "a", "b": "b"},
        primary=Primary(METRICS[primary], "x"),
        runs=runs,
    )
    view = summary_view(report)
    # on screen at once, without scrolling the table: rank, policy, the metric ranked by
    assert list(view.columns[: 2 + len(lead)]) == ["rank", "policy", *lead]
    assert list(view["policy"]) == ["a", "b"] and list(view["Tukey"]) == ["a", "b"]
    if primary == "reward":
        assert list(view["reward/run"]) == [4.0, 1.0]


def test_the_style_sheet_holds_no_control_character():
    # a CSS escape in a Python string ("\2192") became chr(0o21) and "92" on the page
    from analysis.html_report import _CSS

    assert all(ch >= " " or ch == "\n" for ch in _CSS)
    assert "scroll sideways \u2192" in _CSS
