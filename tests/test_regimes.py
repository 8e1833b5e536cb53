"""sweep.csv's result columns (analysis.regimes) and the regime map (figures/regimes):
each policy's primary metric with its 95% CI, paired differences from the reference,
and the winner, or a tie where the best and the second best cannot be told apart."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from analysis_fixtures import write_sweep
from scipy import stats

from analysis.primary import METRICS, Primary
from analysis.regimes import cell_regime, policy_column, regime_fields, with_results
from ledger.contract import SWEEP_RESULT_START, TIE
from ledger.read import read_sweep_index

REGRET = Primary(METRICS["regret"], "test")
REWARD = Primary(METRICS["reward"], "test")


def _runs(values: dict[str, np.ndarray]) -> pd.DataFrame:
    """A per-run table: one row per policy and run, final regret and reward sum."""
    rows = []
    for policy, vals in values.items():
        for run, v in enumerate(vals):
            rows.append({"policy": policy, "run": run, "final_cum_regret": v, "reward_sum": -v})
    return pd.DataFrame(rows)


def _t_interval(x: np.ndarray) -> tuple[float, float]:
    """The oracle: scipy's own t interval of a mean."""
    return stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))


def test_winner_means_and_paired_intervals():
    rng = np.random.default_rng(1)
    world = rng.normal(100, 30, 12)  # shared by the policies run by run
    a = world + rng.normal(0, 1, 12)
    b = world + 10 + rng.normal(0, 1, 12)
    c = world + 40 + rng.normal(0, 1, 12)
    row = cell_regime(_runs({"b": b, "a": a, "c": c}), REGRET, reference="b", compared="c")
    assert row[SWEEP_RESULT_START] == "regret"
    assert (row["winner"], row["best"], row["runner_up"]) == ("a", "a", "b")
    assert row["reference"] == "b" and row["compared"] == "c" and row["runs"] == 12
    assert row[policy_column("mean", "a")] == pytest.approx(a.mean())
    assert (row[policy_column("ci_low", "c")], row[policy_column("ci_high", "c")]) == (
        pytest.approx(_t_interval(c))
    )
    # paired: the shared world cancels, so the interval is that of the differences
    low, high = _t_interval(a - b)
    assert row[policy_column("diff", "a")] == pytest.approx((a - b).mean())
    assert row[policy_column("diff_ci_low", "a")] == pytest.approx(low)
    assert row[policy_column("diff_ci_high", "a")] == pytest.approx(high)
    assert high < 0  # far narrower than the unpaired spread of 30
    assert np.isnan(row[policy_column("diff", "b")])  # the reference itself
    assert row["difference"] == pytest.approx((c - b).mean())
    assert (row["margin_ci_low"], row["margin_ci_high"]) == pytest.approx(_t_interval(a - b))


def test_a_paired_interval_holding_zero_is_a_tie():
    rng = np.random.default_rng(2)
    world = rng.normal(100, 30, 10)
    noise = rng.normal(0, 5, 10)
    row = cell_regime(_runs({"a": world + noise, "b": world - noise, "c": world + 50}), REGRET, "a")
    assert row["winner"] == TIE
    assert {row["best"], row["runner_up"]} == {"a", "b"}
    assert row["margin_ci_low"] < 0 < row["margin_ci_high"]


def test_identical_policies_tie_and_one_run_cannot_decide():
    same = np.array([3.0, 5.0, 4.0])
    assert cell_regime(_runs({"a": same, "b": same}), REGRET)["winner"] == TIE
    assert cell_regime(_runs({"a": [1.0], "b": [2.0]}), REGRET)["winner"] == TIE


def test_higher_is_better_metric_and_absent_reference():
    a = np.array([10.0, 11.0, 12.0, 13.0])
    # reward is higher-better: 'b' (regret lower) has the higher reward_sum = -regret
    row = cell_regime(_runs({"a": a, "b": a - 5}), REWARD, reference="missing")
    assert row[SWEEP_RESULT_START] == "reward"
    assert row["winner"] == "b"
    # an absent reference: the best policy by the primary metric, as paired.csv does
    assert row["reference"] == "b" and row["compared"] == "a"
    assert row["difference"] == pytest.approx(-5.0)


def test_sweep_csv_gains_results_and_still_reads_as_the_index(tmp_path):
    import analysis

    folder, index = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), runs=3)
    report = analysis.analyze(folder)
    text = report.statistics_files()["sweep.csv"]
    (folder / "sweep.csv").write_text(text)
    table = pd.read_csv(folder / "sweep.csv")
    assert list(table.columns[: len(index.columns)]) == list(index.columns)
    assert table.columns[len(index.columns)] == SWEEP_RESULT_START
    assert set(table["winner"]) <= {"random", "informed_static", "linucb_hybrid", TIE}
    assert table["reference"].eq("informed_static").all()
    pd.testing.assert_frame_equal(read_sweep_index(folder), index.astype({"cell": str}))
    # analysed again: the same file (the results replace themselves, never pile up)
    assert analysis.analyze(folder).statistics_files()["sweep.csv"] == text


def test_with_results_keeps_cells_without_results():
    index = pd.DataFrame({"cell": ["x", "y"], "f": [1, 2]})
    results = pd.DataFrame([{"cell": "y", "primary": "regret", "winner": "a"}])
    merged = with_results(index, results)
    assert list(merged.columns) == ["cell", "f", "primary", "winner"]
    assert merged["winner"].isna().tolist() == [True, False]


def test_regime_fields_are_the_swept_fields_that_vary():
    index = pd.DataFrame(
        {
            "cell": ["a", "b"],
            "humans": [json.dumps({}), json.dumps({})],
            "humans.proficiency_step": [0.0, 0.1],
            "n_actors": [4, 6],
        }
    )
    assert regime_fields(index) == ["humans.proficiency_step"]


def _table(fields: dict[str, list], winners: list[str]) -> pd.DataFrame:
    n = len(winners)
    diff = np.linspace(-20, 20, n)
    return pd.DataFrame(
        {
            "cell": [f"c{i}" for i in range(n)],
            **fields,
            "primary": "regret",
            "reference": "informed_static",
            "compared": "linucb_hybrid",
            "winner": winners,
            "best": [w if w != TIE else "linucb_hybrid" for w in winners],
            "runner_up": ["informed_static"] * n,
            "difference": diff,
            "difference_ci_low": diff - 5,
            "difference_ci_high": diff + 5,
        }
    )


@pytest.mark.parametrize("n_fields", [1, 2, 3])
def test_regime_map_writes_png_and_svg_for_any_number_of_fields(tmp_path, n_fields):
    from analysis.figures.regimes import regimes

    winners = ["linucb_hybrid", TIE, "informed_static", "informed_static", TIE, "linucb_hybrid"]
    fields = {
        "humans.proficiency_step": [0.0, 0.02, 0.04, 0.06, 0.08, 0.1],
        "humans.proficiency_cap": [1.5, 3.0, 10.0, 30.0, 100.0, 200.0],
        "actors.crew": [1, 2, 3, 1, 2, 3],
    }
    fields = dict(list(fields.items())[:n_fields])
    paths = regimes(_table(fields, winners), tmp_path, list(fields))
    assert [p.name for p in paths] == ["regimes.png", "regimes.svg"]
    assert all(p.stat().st_size > 1000 for p in paths)
    svg = paths[1].read_text()
    assert "tie" in svg and "linucb_hybrid wins" in svg


def test_regime_map_of_no_varying_field_is_not_drawn(tmp_path):
    from analysis.figures.regimes import regimes

    assert regimes(_table({}, ["a"]), tmp_path, []) == []


# -- sensitivity.csv (SALib's RBD-FAST, an optional extra) ----------------------------


def _sampled_table(n: int, seed: int = 0) -> pd.DataFrame:
    """A sampled sweep's table whose difference depends on field a only."""
    from scipy.stats import qmc

    u = qmc.LatinHypercube(d=2, rng=np.random.default_rng(seed)).random(n)
    noise = np.random.default_rng(seed + 1).normal(0, 0.05, n)
    return pd.DataFrame(
        {
            "cell": [f"sample-{j}" for j in range(n)],
            "a": u[:, 0],
            "b": 10 * u[:, 1],
            "difference": 10 * u[:, 0] + noise,
            "mean:p": 3 + 10 * u[:, 0] + noise,
        }
    )


def _design(kind: str = "lhs", grid: tuple[str, ...] = ()):
    from analysis.regimes import SweepDesign

    return SweepDesign(kind, {"a": (0.0, 1.0, False), "b": (0.0, 10.0, False)}, grid)


def test_sensitivity_indices_find_the_field_that_matters():
    pytest.importorskip("SALib")
    from analysis.regimes import sensitivity_table

    table, note = sensitivity_table(_sampled_table(64), _design())
    assert "first-order Sobol indices" in note
    got = table.set_index(["output", "field"])
    # Y = 10 a + noise: a explains all of its variance, b none
    assert got.loc[("difference", "a"), "S1"] > 0.8
    assert abs(got.loc[("difference", "b"), "S1"]) < got.loc[("difference", "b"), "S1_conf"] + 0.2
    assert set(got.index.get_level_values("output")) == {"difference", "mean:p"}
    assert (table["cells"] == 64).all() and (table["method"] == "rbd_fast").all()
    # a fixed bootstrap seed: the same table gives the same file
    again, _ = sensitivity_table(_sampled_table(64), _design())
    pd.testing.assert_frame_equal(table, again)


def test_sensitivity_indices_are_per_grid_cell_when_a_grid_is_crossed():
    pytest.importorskip("SALib")
    from analysis.regimes import sensitivity_table

    table = pd.concat([_sampled_table(32).assign(g=g) for g in ("off", "on")], ignore_index=True)
    got, _ = sensitivity_table(table, _design(grid=("g",)))
    assert list(got.columns[:1]) == ["g"] and set(got["g"]) == {"off", "on"}
    assert (got["cells"] == 32).all()


def test_no_sensitivity_file_without_a_sampled_design_or_enough_cells():
    pytest.importorskip("SALib")
    from analysis.regimes import sensitivity_table

    table, note = sensitivity_table(_sampled_table(64), _design("grid"))
    assert table is None and "need sweep.design lhs or sobol" in note
    table, note = sensitivity_table(_sampled_table(8), _design())
    assert table is None and "8 sampled cells (expected at least 16" in note


def test_without_salib_the_file_is_skipped_with_the_install_hint(monkeypatch):
    import sys

    from analysis.regimes import sensitivity_table

    monkeypatch.setitem(sys.modules, "SALib", None)  # import SALib raises ImportError
    monkeypatch.setitem(sys.modules, "SALib.analyze", None)
    table, note = sensitivity_table(_sampled_table(64), _design())
    assert table is None
    assert note == (
        "sensitivity.csv: not written: SALib is not installed "
        "(expected it for the indices: pip install 'mission-sim[sensitivity]')"
    )


def test_a_sweep_written_without_analysis_primary_takes_each_cells_saved_setting(tmp_path):
    import analysis
    from analysis.primary import PREDATES

    folder, index = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), runs=3)
    first, second = index["cell"]
    # the cells' saved scenarios are resolved: one says reward, the other predates the field
    (folder / first / "scenario.resolved.yaml").write_text(
        "name: synthetic\nanalysis:\n  primary: reward\n"
    )
    # mission.cli.analyze passes PREDATES when the sweep's file names no primary
    regimes = analysis.analyze(folder, primary=PREDATES).regimes.set_index("cell")
    assert regimes.loc[first, "primary"] == "reward"
    assert not regimes.loc[first, "lower_is_better"]
    assert regimes.loc[second, "primary"] == "regret"


def test_the_sweep_page_shows_the_regimes_table(tmp_path):
    import analysis
    from analysis.html_report import write_sweep_report

    folder, _ = write_sweep(tmp_path / "sweep", actors=(4, 8), subtasks=(3,), runs=3)
    report = analysis.analyze(folder)
    write_sweep_report(folder, report)
    page = (folder / "report.html").read_text()
    assert "<h2>Regimes</h2>" in page
    for winner in report.regimes["winner"]:
        assert f"<td>{winner}</td>" in page


@pytest.mark.slow
def test_a_sampled_sweep_runs_resumes_and_analyses_again(tmp_path):
    """The whole path: an lhs sweep's cells run on the study's seed, sweep.csv gets its
    results, a resume keeps the finished cells, and analyze rewrites the same file."""
    import yaml

    from mission.cli import main

    scenario = {
        "name": "sampled",
        "clock": {"duration_days": 0.3},
        "actors": {"crew": 2, "ground": 2},
        "policies": ["informed_static", "linucb_hybrid"],
        "runs": 6,
        "seed": 5,
        "output": {"trace_run": None},
        "stop": {"half_width": 50.0, "min_runs": 5, "block": 1},
        "sweep": {
            "design": "lhs",
            "samples": 3,
            "ranges": {"humans.proficiency_step": [0.0, 0.1], "actors.crew": [1, 3]},
        },
    }
    path = tmp_path / "sampled.yaml"
    path.write_text(yaml.safe_dump(scenario))
    out = tmp_path / "out"
    assert main([str(path), "--out", str(out), "--no-figures", "--jobs", "1"]) == 0
    table = pd.read_csv(out / "sweep.csv")
    assert list(table["cell"]) == ["sample-0", "sample-1", "sample-2"]
    assert sorted(table["actors.crew"]) == [1, 2, 3]  # one per stratum of [1, 3]
    # stop: each cell ends at its first narrow look (5 or 6 runs), and says how many it ran
    assert table["runs"].between(5, 6).all() and table["runs_asked"].eq(6).all()
    assert table["runs_needed"].eq(table["runs"]).all()
    assert set(table["winner"]) <= {"informed_static", "linucb_hybrid", TIE}
    text = (out / "sweep.csv").read_text()
    assert main([str(path), "--out", str(out), "--resume", "--no-figures"]) == 0
    assert main(["analyze", str(out), "--no-figures"]) == 0
    assert (out / "sweep.csv").read_text() == text
