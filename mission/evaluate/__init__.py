"""Off-policy evaluation of a target policy from a result folder, judged against truth.

``evaluate(folder, "linucb_hybrid", {...}, truth=True)``: the logging policy's rows
and rebuilt worlds (:mod:`mission.evaluate.logged`), the estimates of
:mod:`analysis.ope` for the target (per-decision estimators for a fixed target,
replay for any), and with ``truth`` the target replayed in the same worlds
(:mod:`mission.evaluate.targets`): each estimator's error, and over groups of runs
(one group = one independent evaluation) its bias, RMSE and interval coverage.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from analysis.ope import (
    ESTIMATORS,
    Estimate,
    FixedChoices,
    bootstrap_interval,
    draw_choices,
    estimate,
    importance_weights,
    overflowing_weight,
    replay,
    ridge_reward_model,
)
from mission.evaluate.logged import EvaluationError, LoggedStudy, load_logged
from mission.evaluate.targets import (
    FIXED,
    fixed_probabilities,
    kind_of,
    myopic_truth,
    replay_copies,
    target_scenario,
    truth,
)

__all__ = ["Evaluation", "EvaluationError", "GroupStats", "evaluate", "load_logged"]

OUTCOMES = ("reward", "regret")


@dataclass(frozen=True)
class GroupStats:
    """One estimator over independent groups of runs: error against truth."""

    groups: int
    bias: float
    rmse: float
    coverage: float
    errors: np.ndarray
    bias_myopic: float = float("nan")  # against the target's value on the logger's path


@dataclass
class Evaluation:
    logging: str
    logging_name: str
    target: str
    params: dict[str, Any]
    kind: str
    runs: int
    events: int
    estimates: dict[str, dict[str, Estimate]]  # outcome -> estimator -> estimate
    truth: dict[str, float] | None = None
    myopic: dict[str, float] | None = None
    groups: dict[str, dict[str, GroupStats]] = field(default_factory=dict)
    group_size: int = 0
    seconds: dict[str, float] = field(default_factory=dict)
    accepted: float = 0.0  # share of logged events replay accepted
    #: why the estimates may not be the target's own value (``path_dependence``)
    warnings: list[str] = field(default_factory=list)

    def errors(self, outcome: str = "reward") -> dict[str, float]:
        if self.truth is None:
            return {}
        return {k: e.value - self.truth[outcome] for k, e in self.estimates[outcome].items()}


def path_dependence(scenario) -> str | None:
    """Why a log of this scenario's world cannot give a target's own value, or None.

    Off-policy estimators reweight the rewards that were logged. Where the model makes
    a reward depend on the choices before it, the target would have met other rewards
    than any logged: proficiency that grows with each assignment, and in task mode
    actors kept busy (and delays) by earlier help. The estimates are then the target's
    value on the logger's path, not on its own. (Task mode, where earlier help also
    keeps actors busy, is refused by ``evaluate`` before this is asked.)
    """
    h = scenario.humans
    grows = h.proficiency_cap is None or h.proficiency_cap > h.proficiency_start
    if not (h.proficiency_step > 0 and grows):
        return None
    cap = "no cap" if h.proficiency_cap is None else f"cap {h.proficiency_cap:g}"
    return (
        f"rewards depend on the path: proficiency grows with each assignment "
        f"(humans.proficiency_step {h.proficiency_step:g}, {cap}). The estimates below "
        "are the target's value at the logger's proficiencies, not its value on its "
        "own path: too high for a target that spreads "
        "its requests more than the logger, too low for one that specialises (docs/ope.md, "
        "the non-i.i.d. finding); --truth replays the target in the same worlds"
    )


def _outcomes(study: LoggedStudy, q: np.ndarray, runs: slice) -> dict[str, tuple]:
    """Outcome -> (logged y, model predictions): regret is oracle - reward on the log."""
    q_regret = study.oracle[runs][..., None] - q
    return {"reward": (study.reward[runs], q), "regret": (study.regret[runs], q_regret)}


def _per_decision(
    study: LoggedStudy, target: np.ndarray, runs: slice, seed: int
) -> dict[str, dict[str, Estimate]]:
    R = study.action[runs].shape[0]
    if R == 0:
        return {}
    n_sub = study.model.n_subtasks
    q = ridge_reward_model(
        study.features[runs], study.subtask[runs], study.action[runs], study.reward[runs], n_sub
    )
    out = {}
    for name, (y, qy) in _outcomes(study, q, runs).items():
        out[name] = estimate(y, study.action[runs], study.pscore[runs], target[runs], qy, seed=seed)
    return out


def _check_weights(study: LoggedStudy, target: np.ndarray, policy: str) -> None:
    """Refuse, naming the run and event, importance weights the estimators cannot sum."""
    weights = importance_weights(target, study.action, study.pscore)
    where = overflowing_weight(weights)
    if where is None:
        return
    r, e = where
    raise EvaluationError(
        f"{study.folder}: run {study.runs[r]}, event {e} of policy {study.label!r}: the "
        f"importance weight {weights[r, e]:.3g} (target {policy} probability "
        f"{weights[r, e] * study.pscore[r, e]:.3g} / logged probability "
        f"{study.pscore[r, e]:.3g}) is too large for the estimators' sums to stay finite; "
        "a logged probability this close to 0 cannot be reweighted (refused, no estimate)"
    )


def _replay_estimate(
    accepted: np.ndarray, y: np.ndarray, runs: slice, rng: np.random.Generator
) -> Estimate:
    a, yy = accepted[runs], y[runs]
    num = np.where(a, yy, 0.0).sum(axis=1)
    count = a.sum(axis=1).astype(float)
    total = count.sum()
    value = float(num.sum() / total) if total > 0 else float("nan")
    lo, hi = bootstrap_interval(num, count, rng)
    return Estimate("replay", value, lo, hi, float(total), int(yy.size))


def evaluate(
    folder: str | Path,
    policy: str,
    params: dict[str, Any] | None = None,
    logging: str | None = None,
    with_truth: bool = False,
    group: int = 5,
    seed: int = 0,
    study: LoggedStudy | None = None,
) -> Evaluation:
    """Estimates of ``policy(**params)``'s mean reward and regret per event from the log.

    ``study``: the folder's logged study already loaded (``load_logged``), to evaluate
    several targets from one read of the ledger. Raises :class:`EvaluationError` (one
    line for the user) on input it refuses.
    """
    clock = time.perf_counter()
    seconds: dict[str, float] = {}
    if study is None:
        study = load_logged(Path(folder), logging)
    scenario = target_scenario(study, policy, dict(params or {}))
    kind = kind_of(scenario)
    seconds["load"] = time.perf_counter() - clock
    R, E = study.action.shape
    everything = slice(0, R)

    clock = time.perf_counter()
    estimates: dict[str, dict[str, Estimate]] = {o: {} for o in OUTCOMES}
    target = None
    if kind == FIXED:
        target = fixed_probabilities(study, scenario)
        _check_weights(study, target, policy)
        for o, table in _per_decision(study, target, everything, seed).items():
            estimates[o].update(table)
    seconds["per_decision"] = time.perf_counter() - clock

    clock = time.perf_counter()
    if target is not None:
        # a fixed target's choice does not depend on its history: draw it beforehand
        choices = draw_choices(target, seed + 3)
        make_target = lambda r: FixedChoices(choices[r])  # noqa: E731
    else:
        make_target = replay_copies(study, scenario)
    result = replay(
        make_target,
        study.action,
        study.pscore,
        study.reward,
        outcomes={"reward": study.reward, "regret": study.regret},
        seed=seed,
    )
    for o in OUTCOMES:
        estimates[o]["replay"] = result.estimates[o]
    seconds["replay"] = time.perf_counter() - clock

    evaluation = Evaluation(
        logging=study.label,
        logging_name=study.name,
        target=policy,
        params=dict(params or {}),
        kind=kind,
        runs=R,
        events=E,
        estimates=estimates,
        seconds=seconds,
        accepted=float(result.accepted.mean()),
    )
    why = path_dependence(study.scenario)
    if why is not None:
        evaluation.warnings.append(why)
    if with_truth:
        clock = time.perf_counter()
        true_runs = truth(study, scenario)
        seconds["truth"] = time.perf_counter() - clock
        evaluation.truth = {o: float(true_runs[o].mean()) for o in OUTCOMES}
        myopic_runs = myopic_truth(study, target) if target is not None else None
        if myopic_runs is not None:
            evaluation.myopic = {o: float(myopic_runs[o].mean()) for o in OUTCOMES}
        clock = time.perf_counter()
        evaluation.groups = _over_groups(
            study, target, result.accepted, true_runs, myopic_runs, group, seed
        )
        evaluation.group_size = group
        seconds["groups"] = time.perf_counter() - clock
    return evaluation


def _over_groups(study, target, accepted, true_runs, myopic_runs, size, seed):
    """Each estimator's error over consecutive groups of ``size`` runs (independent worlds)."""
    R = study.action.shape[0]
    G = R // size
    if G < 2 or size < 2:
        return {}
    rng = np.random.default_rng(seed + 7)
    found: dict[str, dict[str, list]] = {o: {} for o in OUTCOMES}
    for g in range(G):
        runs = slice(g * size, (g + 1) * size)
        tables = _per_decision(study, target, runs, seed + g) if target is not None else {}
        for o, y in (("reward", study.reward), ("regret", study.regret)):
            table = dict(tables.get(o, {}))
            table["replay"] = _replay_estimate(accepted, y, runs, rng)
            t = float(true_runs[o][runs].mean())
            m = float(myopic_runs[o][runs].mean()) if myopic_runs is not None else float("nan")
            for name, est in table.items():
                found[o].setdefault(name, []).append((est.value, est.lo, est.hi, t, m))
    out: dict[str, dict[str, GroupStats]] = {}
    for o, by_name in found.items():
        out[o] = {}
        for name in (*ESTIMATORS, "replay"):
            if name not in by_name:
                continue
            v, lo, hi, t, m = (np.array(c) for c in zip(*by_name[name], strict=True))
            err = v - t
            out[o][name] = GroupStats(
                groups=len(v),
                bias=float(err.mean()),
                rmse=float(np.sqrt((err**2).mean())),
                coverage=float(((lo <= t) & (t <= hi)).mean()),
                errors=err,
                bias_myopic=float((v - m).mean()) if np.isfinite(m).all() else float("nan"),
            )
    return out
