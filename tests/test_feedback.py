"""assistance.feedback (task mode): with on_completion a policy hears a request's reward
when the help and its light round trip end, and decides the requests raised meanwhile
without it; immediate is the study's (and every earlier version's) behaviour, which a
folder saved before the field keeps when it resumes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml

import policies
from mission.config import load_scenario
from mission.config.loading import load_saved_scenario
from mission.study import run_study
from policies import BaseSelector, Decision

LOG: list[tuple] = []


@policies.register("test_feedback_recorder")
class Recorder(BaseSelector):
    """The first available actor; logs every select and update with its request."""

    def select(self, request):
        LOG.append(("select", request.event, request.hours))
        return Decision(int(np.flatnonzero(request.available)[0]), 1.0)

    def update(self, request, decision, reward):
        LOG.append(("update", request.event, reward, decision.actor))


def _study(tmp_path: Path, feedback: str) -> pd.DataFrame:
    LOG.clear()
    scenario = load_scenario(
        Path("scenarios/mars_traverse.yaml"),
        {
            "policies": [{"name": "test_feedback_recorder"}],
            "runs": 1,
            "clock.duration_days": 1.0,
            "assistance.feedback": feedback,
            "output.trace_run": None,
        },
    )
    out = tmp_path / feedback
    assert run_study(scenario, out, jobs=1).ok
    return pd.read_csv(out / "ledger.csv")


def test_on_completion_tells_the_reward_when_the_help_ends(tmp_path) -> None:
    ledger = _study(tmp_path, "on_completion").set_index("event")
    log = list(LOG)
    selects = [e for kind, e, *_ in log if kind == "select"]
    updates = [
        (e, reward, actor) for kind, e, reward, actor in (x for x in log if x[0] == "update")
    ]
    assert selects == list(range(len(ledger)))
    # every reward told is the one its request got, to the chosen actor
    for e, reward, actor in updates:
        assert reward == pytest.approx(ledger.loc[e, "observed_reward"], rel=1e-9)
        assert ledger.loc[e, "actor"] == ["Hab-1", "Hab-2", "Earth-1", "Earth-2"][actor]
    # ... and no earlier than the help ended: every request decided before the update
    # was raised no later than that end, every one decided after it no earlier
    position = {("update", x[1]): i for i, x in enumerate(log) if x[0] == "update"}
    for e, *_ in updates:
        end = ledger.loc[e, "end_hours"]
        before = [x[2] for x in log[: position[("update", e)]] if x[0] == "select"]
        after = [x[2] for x in log[position[("update", e)] :] if x[0] == "select"]
        assert max(before) <= end + 1e-9 and (not after or min(after) >= end - 1e-9)
    # several decisions are outstanding at once: help lasts, light crosses 42 minutes
    outstanding, most = set(), 0
    for x in log:
        if x[0] == "select":
            outstanding.add(x[1])
        else:
            outstanding.discard(x[1])
        most = max(most, len(outstanding))
    assert most >= 2


def test_immediate_tells_each_reward_at_its_decision(tmp_path) -> None:
    ledger = _study(tmp_path, "immediate")
    kinds = [(x[0], x[1]) for x in LOG]
    expected = [step for e in range(len(ledger)) for step in (("select", e), ("update", e))]
    assert kinds == expected


@pytest.mark.slow
def test_the_feedback_changes_a_learners_choices_and_no_one_elses(tmp_path) -> None:
    ledgers = {}
    for feedback in ("immediate", "on_completion"):
        scenario = load_scenario(
            Path("scenarios/feedback_delay.yaml"),
            {
                "sweep": None,
                "policies": [{"name": "informed_static"}, {"name": "klempucb"}],
                "runs": 5,
                "assistance.feedback": feedback,
                "output.trace_run": None,
            },
        )
        out = tmp_path / feedback
        assert run_study(scenario, out, jobs=1).ok
        ledgers[feedback] = pd.read_csv(out / "ledger.csv")
    a, b = ledgers["immediate"], ledgers["on_completion"]
    table_a, table_b = (x[x.policy == "informed_static"].reset_index(drop=True) for x in (a, b))
    pd.testing.assert_frame_equal(table_a, table_b)  # a table learns nothing: the same run
    learner_a, learner_b = (x[x.policy == "klempucb"] for x in (a, b))
    first_a, first_b = (x.groupby("run").head(1)["actor"].tolist() for x in (learner_a, learner_b))
    assert first_a == first_b  # nothing to learn before the first reward
    # a reward held back changes later choices in some runs (here 3 of the 5: at seed
    # 2018 the 20-run measurement of docs/model.md 9.2 differs in runs 0, 2 and 4)
    regret_a, regret_b = (x.groupby("run")["regret"].sum() for x in (learner_a, learner_b))
    assert (regret_a != regret_b).sum() >= 1


def test_a_saved_scenario_without_the_field_resumes_with_the_old_behaviour(tmp_path) -> None:
    new = load_scenario(Path("scenarios/mars_traverse.yaml"))
    assert new.assistance.feedback == "on_completion"  # the default for new studies
    doc = yaml.safe_load(new.resolved_yaml())
    del doc["assistance"]["feedback"]  # as an earlier version wrote it
    old = tmp_path / "scenario.resolved.yaml"
    old.write_text(yaml.safe_dump(doc, sort_keys=False))
    saved = load_saved_scenario(old)
    assert saved.assistance.feedback == "immediate"
    # its fingerprint is the one the earlier version computed (the field left out)
    assert (
        saved.fingerprint()
        == load_scenario(old, {"assistance.feedback": "immediate"}).fingerprint()
    )
    assert saved.fingerprint() != new.fingerprint()
