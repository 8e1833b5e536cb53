"""Known-answer tests of the analysis layer (loading and statistics)."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from analysis import anova, crossover, load, load_trace, regret_curves, summary_table, tukey
from analysis.report_text import render
from analysis.stats import (
    compact_letters,
    compare_crossover,
    crossover_by_cell,
    poor_choices,
    scaling_fit,
)
from analysis.tables import analyze

try:
    from analysis_fixtures import (
        make_ledger,
        make_trace,
        write_ledger,
        write_study,
        write_sweep,
        write_value_sweep,
    )
except ImportError:  # tests/ imported as a package
    from tests.analysis_fixtures import (
        make_ledger,
        make_trace,
        write_ledger,
        write_study,
        write_sweep,
        write_value_sweep,
    )


def tiny_ledger(rows: dict[str, list[list[float]]], **extra: dict) -> pd.DataFrame:
    """Ledger from {policy: [[regret of each event] per run]}, ordered run, policy, event."""
    frames = []
    runs = len(next(iter(rows.values())))
    for run in range(runs):
        for policy, per_run in rows.items():
            regret = np.asarray(per_run[run], dtype=float)
            frame = pd.DataFrame(
                {
                    "run": run,
                    "policy": policy,
                    "event": np.arange(len(regret)),
                    "regret": regret,
                    "cum_regret": np.cumsum(regret),
                }
            )
            for column, values in extra.items():
                frame[column] = values[policy][run]
            frames.append(frame)
    return pd.concat(frames, ignore_index=True)


# --------------------------------------------------------------------------- ANOVA


def test_anova_hand_computed():
    # Run means (each the mean of two events m - 0.5, m + 0.5):
    #   A: 1, 2, 3 (mean 2)   B: 2, 3, 4 (mean 3)   C: 5, 6, 7 (mean 6)
    # grand mean = 33/9 = 11/3
    # SS_between = 3 * [(2 - 11/3)^2 + (3 - 11/3)^2 + (6 - 11/3)^2] = 3 * (25 + 4 + 49)/9 = 26
    # SS_within  = 2 + 2 + 2 = 6, SS_total = 32
    # df = (2, 6); F = (26/2) / (6/6) = 13; eta^2 = 26/32 = 0.8125
    # p = P(F(2, 6) > 13) = (1 + 2*13/6)^(-6/2) = (16/3)^-3 = 27/4096
    means = {"A": [1, 2, 3], "B": [2, 3, 4], "C": [5, 6, 7]}
    ledger = tiny_ledger({p: [[m - 0.5, m + 0.5] for m in ms] for p, ms in means.items()})
    res = anova(ledger)
    assert (res.df_between, res.df_within) == (2, 6)
    assert res.f == pytest.approx(13.0)
    assert res.eta_squared == pytest.approx(0.8125)
    assert res.p == pytest.approx(27 / 4096)
    assert "F(2, 6) = 13" in res.text()


def test_anova_single_policy_is_nan_not_error():
    res = anova(tiny_ledger({"A": [[1.0], [2.0]]}))
    assert math.isnan(res.f) and res.df_between == 0


# --------------------------------------------------------------------------- crossover


def curves_from(policy: list[float], reference: list[float], se_p=0.0, se_r=0.0) -> pd.DataFrame:
    n = len(policy)
    return pd.DataFrame(
        {
            "policy": ["linucb_hybrid"] * n + ["informed_static"] * n,
            "event": list(range(n)) * 2,
            "cum_regret_mean": policy + reference,
            "cum_regret_se": [se_p] * n + [se_r] * n,
        }
    )


def test_crossover_known_event():
    res = crossover(curves_from([12, 12, 12, 8, 8, 8, 8, 8], [10] * 8))
    assert res.event == 3
    assert "event 3" in res.reason


def test_crossover_bands_matter():
    # ref band bottom = 10 - 5*0.1 = 9.5; policy 9.0 + 5*0.2 = 10 (not below), 8.9 + 0.5 = 9.4 is.
    curves = curves_from([9.0, 9.0, 8.9, 8.9], [10.0] * 4, se_p=0.2, se_r=0.1)
    curves.loc[[2, 3], "cum_regret_se"] = 0.1
    assert crossover(curves, z=5.0).event == 2
    # With z = 0 the plain means already differ from event 0.
    assert crossover(curves, z=0.0).event == 0


def test_crossover_never():
    res = crossover(curves_from([12, 11, 10, 10], [10, 10, 10, 10]))
    assert res.event is None
    assert "never" in res.reason


def test_crossover_crosses_back_only_final_counts():
    # Below at events 1, 2, above again at 3, below for good from 4.
    res = crossover(curves_from([12, 8, 8, 12, 8, 8, 8, 8], [10] * 8))
    assert res.event == 4
    assert "did not last" in res.reason


def test_crossover_lost_at_end_is_none():
    res = crossover(curves_from([12, 8, 8, 8, 12], [10] * 5))
    assert res.event is None and "earlier" in res.reason


def test_crossover_missing_policy():
    res = crossover(curves_from([1, 2], [3, 4]), policy="klempucb")
    assert res.event is None
    # absent, not "never crossed": nothing was compared (issue #14)
    assert res.absent == ("klempucb",) and res.verdict() == "not computed"
    assert "klempucb" in res.reason and res.reason.startswith("absent from the study")


def test_crossover_from_synthetic_ledger():
    ledger = make_ledger(runs=6, events=200, seed=1)
    res = crossover(regret_curves(ledger))
    assert res.event is not None and 40 < res.event < 150


# --------------------------------------------------------------------------- summary


def test_summary_table_hand_computed():
    # "zeta" appears first but is worse: row order must stay (zeta, alpha), ranks (2, 1).
    # zeta regrets per run: [1, 2], [2, 2], [3, 2] -> final cum 3, 4, 5: mean 4, sd 1.
    # t_{0.975, 2} = 4.302652729911275 -> CI = 4 -+ 4.3027/sqrt(3) = [1.51586, 6.48414].
    # regret per event = 12/6 = 2; rewards 0.1 0.3 0.2 0.2 0.5 0.5 -> 1.8/6 = 0.3;
    # one asleep event in six -> 1/6.
    regrets = {"zeta": [[1, 2], [2, 2], [3, 2]], "alpha": [[0, 1], [1, 1], [1, 1]]}
    reward = {"zeta": [[0.1, 0.3], [0.2, 0.2], [0.5, 0.5]], "alpha": [[1, 1], [1, 1], [1, 1]]}
    asleep = {"zeta": [[True, False], [False, False], [False, False]], "alpha": [[False] * 2] * 3}
    ledger = tiny_ledger(regrets, reward=reward, asleep=asleep)
    table = summary_table(ledger)
    assert list(table["policy"]) == ["zeta", "alpha"]
    assert list(table["rank"]) == [2, 1]
    z = table.iloc[0]
    half = 4.302652729911275 / math.sqrt(3)
    assert z["runs"] == 3 and z["events_per_run"] == 2
    assert z["final_cum_regret"] == pytest.approx(4.0)
    assert z["ci_low"] == pytest.approx(4 - half) and z["ci_high"] == pytest.approx(4 + half)
    assert z["regret_per_event"] == pytest.approx(2.0)
    assert z["mean_reward"] == pytest.approx(0.3)
    assert z["asleep_share"] == pytest.approx(1 / 6)
    a = table.iloc[1]
    # alpha finals 1, 2, 2: mean 5/3
    assert a["final_cum_regret"] == pytest.approx(5 / 3)
    assert a["asleep_share"] == 0


def test_summary_table_same_from_csv_and_memory(tmp_path):
    ledger = make_ledger(runs=3, events=30)
    path = write_ledger(ledger, tmp_path / "ledger.csv")
    mem, disk = summary_table(ledger), summary_table(load(path))
    pd.testing.assert_frame_equal(mem, disk, rtol=1e-8)


# --------------------------------------------------------------------------- Tukey


def test_tukey_shape_and_significance():
    # A and B overlap (means 1.0 and 1.05 with sd ~0.1); C is far away (mean 5).
    base = [0.9, 1.0, 1.1, 0.95, 1.05, 1.0]
    groups = {"A": base, "B": [v + 0.05 for v in base], "C": [v + 4 for v in base]}
    ledger = tiny_ledger({p: [[v] for v in vs] for p, vs in groups.items()})
    table = tukey(ledger)
    assert table.shape == (3, 7)
    assert list(table.columns) == [
        "policy_a",
        "policy_b",
        "mean_diff",
        "ci_low",
        "ci_high",
        "p",
        "significant",
    ]
    pairs = {(r.policy_a, r.policy_b): r for r in table.itertuples()}
    assert not pairs[("A", "B")].significant and pairs[("A", "B")].p > 0.05
    assert pairs[("A", "C")].significant and pairs[("A", "C")].p < 1e-6
    assert pairs[("A", "C")].mean_diff == pytest.approx(-4.0)
    assert pairs[("A", "C")].ci_low < -4 < pairs[("A", "C")].ci_high
    letters = compact_letters({"A": 1.0, "B": 1.05, "C": 5.0}, table)
    assert letters == {"A": "a", "B": "a", "C": "b"}


# --------------------------------------------------------------------------- scaling


def test_scaling_fit_recovers_exact_coefficients():
    # crossover = 10 + 3 n_actors + 7 n_subtasks exactly; one cell never crossed.
    rows = [
        {"n_actors": na, "n_subtasks": ns, "crossover": 10 + 3 * na + 7 * ns}
        for na in (4, 8, 12, 20)
        for ns in (3, 5)
    ]
    rows.append({"n_actors": 40, "n_subtasks": 9, "crossover": math.nan})
    fit = scaling_fit(pd.DataFrame(rows))
    assert (fit.a, fit.b, fit.c) == pytest.approx((10.0, 3.0, 7.0))
    assert fit.r_squared == pytest.approx(1.0)
    assert (fit.n_used, fit.n_not_crossed) == (8, 1)


def test_scaling_fit_constant_predictor():
    rows = [{"n_actors": na, "n_subtasks": 3, "crossover": 5 + 2 * na} for na in (2, 4, 6)]
    fit = scaling_fit(pd.DataFrame(rows))
    assert fit.b == pytest.approx(2.0) and math.isnan(fit.c)
    assert "n_subtasks" in fit.note


# --------------------------------------------------------------------------- loading


def test_load_file_folder_and_gzip(tmp_path):
    ledger = make_ledger(runs=2, events=10, policies=("linucb_hybrid", "random"))
    write_ledger(ledger, tmp_path / "a" / "ledger.csv")
    write_ledger(ledger, tmp_path / "b" / "ledger.csv.gz")
    from_file = load(tmp_path / "a" / "ledger.csv")
    from_folder = load(tmp_path / "a")
    from_gz = load(tmp_path / "b")
    assert len(from_file) == len(ledger) == len(from_gz)
    pd.testing.assert_frame_equal(from_file, from_folder)
    assert isinstance(from_file["policy"].dtype, pd.CategoricalDtype)
    # Categories keep the scenario's order, not the alphabet.
    assert list(from_file["policy"].cat.categories) == ["linucb_hybrid", "random"]
    assert from_file["asleep"].dtype == bool
    assert np.allclose(from_file["cum_regret"], ledger["cum_regret"])
    narrow = load(tmp_path / "a", columns=["run", "policy", "event", "regret"])
    assert list(narrow.columns) == ["run", "policy", "event", "regret"]


def test_load_sweep_prepends_cell_columns(tmp_path):
    folder, index = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), events=20)
    frame = load(folder)
    assert list(frame.columns[:4]) == ["cell", "actors.crew", "n_actors", "n_subtasks"]
    assert frame.attrs["cell_columns"] == list(index.columns)
    assert len(frame) == 2 * 4 * 3 * 20
    assert set(frame["cell"].astype(str)) == set(index["cell"])
    assert frame.groupby("cell", observed=True)["n_actors"].first().tolist() == [4, 8]
    assert isinstance(frame["policy"].dtype, pd.CategoricalDtype)


def test_load_trace(tmp_path):
    write_study(tmp_path, make_ledger(runs=1, events=5), make_trace())
    trace = load_trace(tmp_path)
    assert {"actor", "hours", "stress"} <= set(trace.columns)
    with pytest.raises(FileNotFoundError):
        load_trace(tmp_path / "nothing")


# --------------------------------------------------------------------------- sweeps, robustness


@pytest.mark.slow
def test_crossover_by_cell_grows_with_size(tmp_path):
    folder, _ = write_sweep(tmp_path / "sweep", actors=(4, 12), subtasks=(3,), events=250)
    table = crossover_by_cell(load(folder))
    assert list(table["n_actors"]) == [4, 12]
    assert table["crossover"].notna().all()
    assert table["crossover"].iloc[1] > table["crossover"].iloc[0]


def test_compare_crossover():
    a = make_ledger(runs=5, events=200, seed=2, scale=10)
    b = make_ledger(runs=5, events=200, seed=3, scale=20)
    cmp = compare_crossover(a, b)
    assert cmp.a.event is not None and cmp.b.event is not None
    assert cmp.difference == cmp.b.event - cmp.a.event > 0
    never = compare_crossover(a, make_ledger(runs=5, events=30, seed=4))
    assert never.b.event is None and never.difference is None


def test_poor_choices_are_asleep_events_of_one_run():
    ledger = make_ledger(runs=2, events=50, asleep_p=0.3)
    poor = poor_choices(ledger, run=1, policy="random")
    expected = ledger[(ledger.run == 1) & (ledger.policy == "random") & ledger.asleep]
    assert len(poor) == len(expected) > 0
    assert list(poor["event"]) == list(expected["event"])


# --------------------------------------------------------------------------- report


def test_analyze_study_reproduces_summary_csv(tmp_path):
    ledger = make_ledger(runs=4, events=200)
    write_study(tmp_path, ledger)
    summary_table(ledger).to_csv(tmp_path / "summary.csv", index=False)
    report = analyze(tmp_path)
    assert report.kind == "study"
    assert report.summary_matches_file is True
    assert report.crossover is not None and report.crossover.event is not None
    assert report.anova.df_between == 2 and len(report.tukey) == 3
    from rich.console import Console

    console = Console(record=True, width=140)
    render(report, console)
    text = console.export_text()
    assert "linucb_hybrid" in text and "ANOVA" in text and "Crossover" in text


@pytest.mark.slow
def test_analyze_sweep(tmp_path):
    folder, _ = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3, 5), events=220)
    report = analyze(folder)
    assert report.kind == "sweep"
    assert len(report.cells) == 4
    assert report.fit is not None and report.fit.n_used + report.fit.n_not_crossed == 4
    from rich.console import Console

    console = Console(record=True, width=140)
    render(report, console)
    assert "cell_0_0" in console.export_text()


# --------------------------------------------------------------------------- sweeps over values


def _render_text(report, width: int = 132) -> str:
    from rich.console import Console

    console = Console(record=True, width=width)
    render(report, console)
    return console.export_text()


@pytest.mark.slow
def test_no_scaling_fit_when_counts_are_constant(tmp_path):
    # A sweep over a model parameter and a context list: counts are the same everywhere.
    folder, index = write_value_sweep(tmp_path / "sweep", runs=2, events=120)
    report = analyze(folder)
    assert report.fit is None and report.scaling_factors == ()
    assert len(report.cells) == len(index)
    text = _render_text(report)
    assert "Scaling fit" not in text
    assert "no scaling fit" in text and "n_subtasks=9 in every cell" in text
    # Short labels, not the JSON text of sweep.csv, and every line fits 132 columns.
    assert "default" in text and "+proficiency+asleep" in text and "proficiency_cap=2" in text
    assert '["time_awake"' not in text and "{}" not in text
    table = text.split("Crossover per sweep cell", 1)[1]
    rows = [line for line in table.splitlines() if line.startswith("│")]
    assert len(rows) == len(index), "a cell's row wrapped onto a second line"
    assert max(map(len, text.splitlines())) <= 132


@pytest.mark.slow
def test_scaling_fit_of_actors_only_when_only_actors_vary(tmp_path):
    folder, _ = write_value_sweep(
        tmp_path / "sweep",
        humans=({}, {"proficiency_cap": 2.0}),
        contexts=(["time_awake", "stress"],),
        n_actors=(4, 8, 12),
        runs=2,
        events=200,
    )
    report = analyze(folder)
    assert report.scaling_factors == ("n_actors",)
    assert report.fit is not None and np.isfinite(report.fit.a)
    assert np.isfinite(report.fit.b) and math.isnan(report.fit.c)
    assert "n_subtasks" not in report.fit.text()  # no "+ nan n_subtasks" term
    text = _render_text(report)
    assert "Scaling fit on n_actors only (n_subtasks=9 in every cell)" in text


def test_scaling_fit_restricted_to_given_factors():
    rows = [
        {"n_actors": na, "n_subtasks": ns, "crossover": 5 + 2 * na + 3 * ns}
        for na in (2, 4, 6)
        for ns in (1, 2)
    ]
    fit = scaling_fit(pd.DataFrame(rows), ["n_actors"])
    assert fit.b == pytest.approx(2.0) and math.isnan(fit.c)
    with pytest.raises(ValueError, match="n_crew"):
        scaling_fit(pd.DataFrame(rows), ["n_crew"])


def test_value_labels_of_lists_mappings_and_scalars():
    from analysis.labels import cell_labels, parse_value, truncate, value_labels

    base = ["time_awake", "time_in_location", "time_since_food", "stress"]
    lists = [base, [*base, "proficiency"], [*base, "proficiency", "asleep", "loc_eva"]]
    # As read back from sweep.csv (JSON text), repeated once per other swept value.
    text = [json.dumps(v) for v in lists]
    assert (
        value_labels([*text, *text]) == ["base", "+proficiency", "+proficiency+asleep+loc_eva"] * 2
    )
    assert value_labels(text, width=12) == ["base", "+proficiency", "+proficienc\u2026"]
    maps = ["{}", '{"proficiency_cap": 2.0}', '{"proficiency_step": 0.01, "proficiency_cap": 5}']
    assert value_labels(maps) == [
        "default",
        "proficiency_cap=2",
        "proficiency_step=0.01, prof\u2026",
    ]
    assert value_labels(maps, width=60)[2] == "proficiency_step=0.01, proficiency_cap=5"
    assert value_labels([math.nan, '{"concentration": 10.0}']) == ["none", "concentration=10"]
    assert value_labels([1, 2.5, True]) == ["1", "2.5", "true"]
    # Lists without shared elements are shown whole; reordered lists are not "base" twice.
    assert value_labels(['["a", "b"]', '["c"]']) == ["a+b", "c"]
    assert value_labels(['["a", "b"]', '["b", "a"]']) == ["a+b", "b+a"]
    assert parse_value("not json {") == "not json {" and parse_value("[1, 2]") == [1, 2]
    assert truncate("abcdef", 4) == "abc\u2026" and truncate("abc", 4) == "abc"
    cells = pd.DataFrame(
        {
            "cell": ["c0", "c1", "c2", "c3"],
            "humans": ["{}", "{}", '{"proficiency_cap": 2}', '{"proficiency_cap": 2}'],
            "rewards.population_seed": [1, 2, 1, 2],
            "n_actors": [4, 4, 4, 4],
        }
    )
    assert cell_labels(cells, sep=" | ") == [
        "humans=default | population_seed=1",
        "humans=default | population_seed=2",
        "humans: proficiency_cap=2 | population_seed=1",
        "humans: proficiency_cap=2 | population_seed=2",
    ]
    assert cell_labels(cells, sep=" | ", names="scalars")[2] == (
        "proficiency_cap=2 | population_seed=1"
    )


def test_label_columns_add_counts_only_to_tell_cells_apart():
    from analysis.labels import label_columns

    # actors.crew fixes n_actors; only the subtask count separates the rest.
    cells = pd.DataFrame(
        {
            "cell": list("abcd"),
            "actors.crew": [2, 2, 4, 4],
            "n_actors": [4, 4, 8, 8],
            "n_crew": [2, 2, 4, 4],
            "n_ground": [2, 2, 4, 4],
            "n_subtasks": [3, 5, 3, 5],
            "crossover": [1.0, 2.0, 3.0, 4.0],
        }
    )
    assert label_columns(cells) == ["actors.crew", "n_subtasks"]
    assert label_columns(cells.drop(columns="actors.crew")) == ["n_actors", "n_subtasks"]


@pytest.mark.slow
def test_package_names_are_the_functions_whatever_was_imported_first():
    import importlib
    import subprocess
    import sys

    # a fresh interpreter: submodules imported before the names
    code = (
        "import analysis.digest, analysis.tables\n"
        "from analysis import load, analyze, write_figures\n"
        "assert callable(load) and callable(analyze) and callable(write_figures), load\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
    assert callable(importlib.import_module("analysis").load)


def test_t_quantile_is_scipy_stats_t_ppf_bit_for_bit():
    from scipy import stats

    from analysis.runs import t_quantile

    df = np.r_[np.arange(1, 2001), 1e6, np.inf, 0.0, -1.0, np.nan]
    for q in (0.9, 0.95, 0.975, 0.995):
        want, got = stats.t.ppf(q, df), t_quantile(q, df)
        assert np.array_equal(want, got, equal_nan=True), q
    assert t_quantile(0.975, 10) == pytest.approx(2.228139, abs=1e-6)  # the t table's value
