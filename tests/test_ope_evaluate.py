"""``mission-sim evaluate`` and ``mission.evaluate`` on small real result folders: the
truth replay (same worlds, same seeds), the non-i.i.d. decomposition, the replay of a
learning target, the refusals, and the figure."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mission.cli import main
from mission.evaluate import evaluate, load_logged
from mission.study import run_study
from tests.conftest import small_scenario

LOGGER = [{"name": "epsilon_greedy", "epsilon": 0.3}, {"name": "linucb_hybrid"}]


def _study(root: Path, name: str, policies: list, **over) -> Path:
    folder = root / name
    run_study(small_scenario(policies=policies, runs=6, **over), folder, jobs=1)
    return folder


@pytest.fixture(scope="module")
def folders(tmp_path_factory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("ope")
    return {
        "logged": _study(root, "logged", LOGGER),
        "iid": _study(root, "iid", LOGGER, humans={"proficiency_step": 0.0}),
        "deterministic": _study(
            root, "det", [{"name": "linucb_hybrid"}, {"name": "informed_static"}]
        ),
        "two": _study(
            root, "two", [{"name": "epsilon_greedy"}, {"name": "softmax", "temperature": 1.0}]
        ),
    }


def test_truth_of_the_logger_itself_is_its_own_ledger(folders) -> None:
    """Same seeds, same label, same worlds: the target's truth run is the logged run."""
    ev = evaluate(folders["logged"], "epsilon_greedy", {"epsilon": 0.3}, with_truth=True, group=2)
    ledger = pd.read_csv(folders["logged"] / "ledger.csv")
    logged = ledger[ledger.policy == "epsilon_greedy"]
    # the ledger holds 10 significant digits
    assert ev.truth["reward"] == pytest.approx(logged.reward.mean(), rel=1e-9)
    assert ev.truth["regret"] == pytest.approx(logged.regret.mean(), rel=1e-9)
    assert ev.kind == "learning" and set(ev.estimates["reward"]) == {"replay"}


def test_rebuilt_world_matches_the_ledger(folders) -> None:
    study = load_logged(folders["logged"])
    assert study.label == "epsilon_greedy"
    chosen = np.take_along_axis(study.expected, study.action[..., None], axis=2)[..., 0]
    np.testing.assert_allclose(chosen, study.reward, rtol=1e-8)
    np.testing.assert_allclose(study.expected.max(axis=2), study.oracle, rtol=1e-8)


def test_without_proficiency_growth_a_fixed_target_truth_is_its_value_on_the_log(folders) -> None:
    """Step 0: rewards do not depend on past choices, so the truth of a deterministic fixed
    target is exactly its value on the logger's path, and the per-decision estimators aim
    at the truth; with growth the two differ."""
    iid = evaluate(folders["iid"], "informed_static", with_truth=True, group=2)
    assert iid.truth["reward"] == pytest.approx(iid.myopic["reward"], rel=1e-9)
    grown = evaluate(folders["logged"], "informed_static", with_truth=True, group=2)
    assert grown.truth["reward"] > grown.myopic["reward"] * 1.05
    assert set(grown.estimates["reward"]) == {"DM", "IPS", "SNIPS", "clipped_IPS", "DR", "replay"}
    for est in grown.estimates["reward"].values():
        assert np.isfinite(est.value) and est.lo <= est.value <= est.hi and est.ess > 0


def test_a_world_whose_rewards_depend_on_the_path_is_said_and_the_bias_has_its_sign(
    folders, capsys
) -> None:
    """Before: with proficiency growth and no --truth, DM, IPS and DR near 17.5 against a
    true 45.5, and no word of it. Growth makes a target's own rewards ones never logged:
    a target that spreads its requests more than the logger (uniform random) is
    estimated too high, one that specialises (the informed table) too low."""
    spread = evaluate(folders["logged"], "random", with_truth=True, group=2)
    special = evaluate(folders["logged"], "informed_static", with_truth=True, group=2)
    for ev in (spread, special):
        assert len(ev.warnings) == 1 and "rewards depend on the path" in ev.warnings[0]
        assert "proficiency_step 0.1, no cap" in ev.warnings[0]
    for name in ("IPS", "SNIPS", "DR"):
        assert spread.estimates["reward"][name].value > spread.truth["reward"]
        assert special.estimates["reward"][name].value < special.truth["reward"]
    assert evaluate(folders["iid"], "random").warnings == []  # no growth: nothing to say
    assert main(["evaluate", str(folders["logged"]), "--policy", "random"]) == 0
    assert "warning: rewards depend on the path" in capsys.readouterr().err


def test_softmax_table_target_probabilities_are_a_distribution(folders) -> None:
    from mission.evaluate.targets import fixed_probabilities, target_scenario

    study = load_logged(folders["logged"])
    scenario = target_scenario(study, "softmax_table", {"temperature": 0.5})
    p = fixed_probabilities(study, scenario)
    np.testing.assert_allclose(p.sum(axis=-1), 1.0, rtol=1e-12)
    # informed table, scores 1 and 0: exp(2) / (exp(2) + 3) for the table's actor
    assert p.max() == pytest.approx(np.exp(2) / (np.exp(2) + 3), rel=1e-12)


@pytest.mark.slow
def test_cli_reports_every_estimator_and_writes_the_figure(folders, capsys) -> None:
    folder = folders["logged"]
    code = main(["evaluate", str(folder), "--policy", "informed_static", "--truth", "--group", "2"])
    out = capsys.readouterr().out
    assert code == 0
    for name in ("DM", "IPS", "SNIPS", "clipped_IPS", "DR", "replay", "coverage"):
        assert name in out
    assert (folder / "figures" / "ope_informed_static_from_epsilon_greedy.png").stat().st_size > 0
    assert (folder / "figures" / "ope_informed_static_from_epsilon_greedy.svg").stat().st_size > 0


def test_cli_learning_target_says_only_replay_applies(folders, capsys) -> None:
    code = main(
        ["evaluate", str(folders["logged"]), "--policy", "linucb_hybrid", "--param", "alpha=0.5"]
    )
    out = capsys.readouterr().out
    assert code == 0 and "only replay applies" in out


def _refused(capsys, argv: list[str], *fragments: str) -> None:
    code = main(["evaluate", *argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for fragment in fragments:
        assert fragment in err, err


def test_refuses_a_deterministic_logging_policy(folders, capsys) -> None:
    folder = str(folders["deterministic"])
    _refused(capsys, [folder, "--policy", "random"], "no logging policy", "deterministic")
    _refused(
        capsys,
        [folder, "--policy", "random", "--logging", "linucb_hybrid"],
        "'linucb_hybrid'",
        "deterministic",
        "undefined",
    )


@pytest.mark.slow
def test_refuses_unknown_target_and_bad_params(folders, capsys) -> None:
    folder = str(folders["logged"])
    _refused(capsys, [folder, "--policy", "linucb_hybird"], "unknown policy", "linucb_hybrid")
    _refused(
        capsys, [folder, "--policy", "linucb_hybrid", "--param", "alpha=high"], "--param alpha"
    )
    _refused(capsys, [folder, "--policy", "linucb_hybrid", "--param", "alpha"], "KEY=VALUE")
    _refused(capsys, [folder, "--policy", "linucb_hybrid", "--param", "beta=1"], "--param beta")
    _refused(capsys, [folder, "--policy", "random", "--logging", "nobody"], "--logging nobody")
    _refused(capsys, [folder, "--policy", "random", "--group", "1"], "--group")


def test_refuses_two_randomised_policies_without_logging(folders, capsys) -> None:
    _refused(capsys, [str(folders["two"]), "--policy", "random"], "--logging")


def test_refuses_a_ledger_without_probability(folders, tmp_path, capsys) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(folders["logged"], copy)
    ledger = pd.read_csv(copy / "ledger.csv").drop(columns=["probability"])
    ledger.to_csv(copy / "ledger.csv", index=False)
    _refused(capsys, [str(copy), "--policy", "random"], "its record")
    _unrecorded(copy)  # another tool's copy: read unverified, then checked
    _refused(capsys, [str(copy), "--policy", "random"], "probability", "propensity")


def _unrecorded(folder) -> None:
    (folder / "ledger.record.json").unlink()
    (folder / "study.json").unlink()


def test_refuses_an_edited_ledger(folders, tmp_path, capsys) -> None:
    copy = tmp_path / "edited"
    shutil.copytree(folders["logged"], copy)
    ledger = pd.read_csv(copy / "ledger.csv")
    ledger.loc[3, "x_stress"] += 1.0
    ledger.to_csv(copy / "ledger.csv", index=False, float_format="%.10g")
    _refused(capsys, [str(copy), "--policy", "random"], "its record")
    _unrecorded(copy)  # without the record, the rebuilt worlds still catch the edit
    _refused(capsys, [str(copy), "--policy", "random"], "differ from the world")


def test_refuses_a_folder_that_is_not_a_result(tmp_path, capsys) -> None:
    _refused(capsys, [str(tmp_path / "nope"), "--policy", "random"], "no such result folder")
    (tmp_path / "empty").mkdir()
    _refused(capsys, [str(tmp_path / "empty"), "--policy", "random"], "scenario.resolved.yaml")


def test_refuses_a_task_mode_folder(tmp_path, capsys) -> None:
    from tests.test_tasks import task_scenario

    folder = tmp_path / "tasks"
    run_study(task_scenario(policies=[{"name": "epsilon_greedy"}], runs=2), folder, jobs=1)
    _refused(capsys, [str(folder), "--policy", "random"], "study mode", "task mode")


def _edited(folders, tmp_path: Path, name: str, policy: str, value) -> tuple[Path, int, int]:
    """A copy of the logged folder with one row of ``policy`` given probability ``value``."""
    copy = tmp_path / name
    shutil.copytree(folders["logged"], copy)
    ledger = pd.read_csv(copy / "ledger.csv", keep_default_na=False)
    i = int(ledger.index[ledger.policy == policy][17])
    ledger["probability"] = ledger["probability"].astype(object)
    ledger.loc[i, "probability"] = value
    ledger.to_csv(copy / "ledger.csv", index=False)
    _unrecorded(copy)  # another tool's ledger: read unverified, so the content checks run
    return copy, int(ledger.loc[i, "run"]), int(ledger.loc[i, "event"])


@pytest.mark.parametrize("value", ["nan", "inf", "0", "-0.2", "1.5", "high", ""])
def test_refuses_a_logged_probability_that_is_not_a_propensity(folders, tmp_path, capsys, value):
    copy, run, event = _edited(folders, tmp_path, "bad", "epsilon_greedy", value)
    shown = value if value in ("nan", "inf", "0", "-0.2", "1.5") else repr(value)
    _refused(
        capsys,
        [str(copy), "--policy", "random"],
        f"policy 'epsilon_greedy' logged probability {shown} at run {run}, event {event}",
        "expected a finite number > 0 and <= 1",
    )


def test_refuses_a_deterministic_policy_row_that_is_not_exactly_one(folders, tmp_path, capsys):
    copy, run, event = _edited(folders, tmp_path, "det", "linucb_hybrid", "0.999")
    _refused(
        capsys,
        [str(copy), "--policy", "random"],
        f"policy 'linucb_hybrid' logged probability 0.999 at run {run}, event {event}",
        "expected exactly 1",
    )


def test_refuses_weights_that_overflow_naming_run_and_event(folders, tmp_path, capsys):
    # 1e-300 is a propensity, but 1/1e-300 squared overflows: was OverflowError in kish_ess
    copy, run, event = _edited(folders, tmp_path, "tiny", "epsilon_greedy", "1e-300")
    _refused(
        capsys,
        [str(copy), "--policy", "random"],
        f"run {run}, event {event} of policy 'epsilon_greedy': the importance weight",
        "logged probability 1e-300",
    )


def test_param_values_are_read_as_a_scenario_file_reads_them() -> None:
    from mission.cli.evaluate import parse_params

    assert parse_params(["alpha=1e-1", "bins=7", "intercept=true"]) == {
        "alpha": 0.1,
        "bins": 7,
        "intercept": True,
    }
    with pytest.raises(ValueError, match="--param bins=010: got 010: a leading zero"):
        parse_params(["bins=010"])
