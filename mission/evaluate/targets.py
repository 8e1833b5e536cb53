"""Targets of an evaluation: the scenario that runs them, their action probabilities
on the logged events (fixed targets), their replay copies (learning targets) and
their truth (the same worlds replayed with the target in the logger's place)."""

from __future__ import annotations

import difflib
from typing import Any

import numpy as np

from mission.config import Scenario, ScenarioError, load_scenario
from mission.engine.choose import run_runs
from mission.engine.model import make_selector
from mission.evaluate.logged import EvaluationError, LoggedStudy
from mission.world import policy_stream
from policies import registry
from policies.base import Decision, Request
from policies.baseline import RandomLanes
from policies.lanes import lanes_of
from policies.warmstart import LearningSelector

FIXED, LEARNING = "fixed", "learning"


def target_scenario(study: LoggedStudy, name: str, params: dict[str, Any]) -> Scenario:
    """The folder's scenario with ``name(**params)`` as its only policy; or EvaluationError."""
    from ledger.contract import RESOLVED_SCENARIO_FILE

    known = registry.names()
    if name not in known:
        near = difflib.get_close_matches(name, known, n=1)
        hint = f"did you mean {near[0]!r}? " if near else ""
        raise EvaluationError(f"--policy {name}: unknown policy ({hint}known: {', '.join(known)})")
    spec = {"name": name, **params}
    try:
        return load_scenario(study.folder / RESOLVED_SCENARIO_FILE, {"policies": [spec]})
    except ScenarioError as exc:
        problem = exc.problems[0]
        field = problem.path.removeprefix("policies[0]").lstrip(".")
        where = f"--param {field}" if field and field != "name" else f"--policy {name}"
        raise EvaluationError(f"{where}: {problem.message}") from None


def kind_of(scenario: Scenario) -> str:
    spec = scenario.policies[0]
    selector = registry.make(spec.name, spec.params)
    return LEARNING if isinstance(selector, LearningSelector) else FIXED


def _settings(study: LoggedStudy, selector) -> list:
    needs = getattr(selector, "requires", ())
    return [
        study.model.setting({k: study.knowledge(r)[k] for k in needs})
        for r in range(len(study.runs))
    ]


def fixed_probabilities(study: LoggedStudy, scenario: Scenario) -> np.ndarray:
    """The fixed target's probability of every actor at every logged event ``(R, E, A)``.

    Its context is the logged world's (the logger's proficiency where the policy sees
    proficiency): a per-decision estimator asks what the target would do *there*.
    """
    spec = scenario.policies[0]
    selector = registry.make(spec.name, spec.params)
    settings = _settings(study, selector)
    rngs = [policy_stream(seed, spec.display) for seed in study.seeds]
    lanes = lanes_of(selector, settings, rngs)
    R, E, A, _ = study.contexts.shape
    out = np.zeros((R, E, A))
    rr = np.arange(R)
    for e in range(E):
        args = (study.subtask[:, e], study.z[:, e], study.contexts[:, e])
        if hasattr(lanes, "probabilities_lanes"):
            out[:, e] = lanes.probabilities_lanes(*args)
        elif isinstance(lanes, RandomLanes):
            out[:, e] = 1.0 / A
        else:
            actors, p = lanes.select_lanes(*args, e, study.hours[e])
            if not (np.asarray(p) == 1.0).all():
                raise EvaluationError(
                    f"--policy {spec.name}: a randomised fixed target that does not give its "
                    "action probabilities (probabilities_lanes): its distribution over the "
                    "actors the logger chose is unknown"
                )
            out[rr, e, actors] = 1.0
    return out


class _ReplayCopy:
    """One run's copy of a learning target, fed that run's logged requests."""

    def __init__(self, study: LoggedStudy, scenario: Scenario, r: int):
        self.study, self.r = study, r
        self.selector = make_selector(scenario, study.model, 0, study.seeds[r], study.knowledge(r))
        self.available = np.ones(study.model.n_actors, dtype=bool)
        self.last: tuple[Request, Decision] | None = None

    def choose(self, event: int) -> int:
        s, r = self.study, self.r
        request = Request(
            int(s.subtask[r, event]),
            s.z[r, event],
            s.contexts[r, event],
            self.available,
            event,
            s.hours[event],
        )
        decision = self.selector.select(request)
        self.last = (request, decision)
        return int(decision.actor)

    def learn(self, event: int, reward: float) -> None:
        request, decision = self.last
        self.selector.update(request, decision, reward)


def replay_copies(study: LoggedStudy, scenario: Scenario):
    """``make_target(r)`` for :func:`analysis.ope.replay`."""
    return lambda r: _ReplayCopy(study, scenario, r)


def truth(study: LoggedStudy, scenario: Scenario) -> dict[str, np.ndarray]:
    """The target's own runs in the logged worlds: per run mean reward and regret ``(R,)``.

    The same seeds give the same humans, failures and noise (common random numbers);
    only the target's choices, and the proficiencies they raise, differ.
    """
    from ledger.contract import REGRET, REWARD

    results = run_runs(scenario, study.runs)
    reward = np.array([r.columns[REWARD].mean() for r in results])
    regret = np.array([r.columns[REGRET].mean() for r in results])
    return {"reward": reward, "regret": regret}


def myopic_truth(study: LoggedStudy, target: np.ndarray) -> dict[str, np.ndarray]:
    """The fixed target's expected value on the logger's path ``(R,)``: what per-decision
    estimators estimate when the world is not i.i.d. (every actor's reward as it was
    *at the logged proficiency*)."""
    reward = (target * study.expected).sum(axis=-1)
    regret = study.expected.max(axis=-1) - reward
    return {"reward": reward.mean(axis=1), "regret": regret.mean(axis=1)}
