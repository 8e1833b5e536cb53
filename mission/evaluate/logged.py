"""A logging policy's rows of a result folder, with the world they were logged in.

The ledger holds the chosen actor's context only. In study mode the world does not
depend on the policies (only proficiency does, and that follows from the logged
choices), so the contexts every actor had at every request are rebuilt exactly from
the folder's resolved scenario and seeds: the *context log* a deployed logger would
have written beside its choices (what OBP calls context and action context). It is
checked against the ledger's own ``x_*`` and ``reward`` columns before use: a folder
whose rebuilt world disagrees with its ledger is refused. Each actor's expected
reward at each request (full feedback) is rebuilt too; only the truth side uses it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ledger.contract import (
    ACTOR,
    EVENT,
    LEDGER_NAMES,
    ORACLE_REWARD,
    POLICY,
    PROBABILITY,
    REGRET,
    RESOLVED_SCENARIO_FILE,
    REWARD,
    RUN,
    SUBTASK,
    actor_column,
    is_parquet,
    ledger_in,
    runs_only,
    shared_column,
)
from mission.config import Scenario, ScenarioError, load_scenario
from mission.engine.model import (
    EventArrays,
    RequestModel,
    knowledge,
)

#: how closely the rebuilt context must match the ledger's 10-digit text
_RTOL, _ATOL = 1e-8, 1e-9


class EvaluationError(ValueError):
    """Input ``evaluate`` refuses: the message is one line, for the user."""


@dataclass
class LoggedStudy:
    """One logging policy's R runs of E events, and the world they were logged in."""

    folder: Path
    scenario: Scenario
    model: RequestModel
    label: str
    name: str
    runs: list[int]
    seeds: list[int]
    action: np.ndarray  # (R, E) logged actor
    pscore: np.ndarray  # (R, E) logged propensity
    reward: np.ndarray  # (R, E) logged (expected) reward
    regret: np.ndarray  # (R, E)
    oracle: np.ndarray  # (R, E) oracle reward on the logger's path
    subtask: np.ndarray  # (R, E)
    hours: list[float]
    z: np.ndarray  # (R, E, k) the policies' shared context
    contexts: np.ndarray  # (R, E, A, d) every actor's policy context (logger's proficiency)
    expected: np.ndarray  # (R, E, A) every actor's expected reward on the logger's path
    tape: EventArrays  # stacked (R, E, ...)
    noise: np.ndarray | None
    informed: list  # per run: the omniscient pass's counts (or None)

    @property
    def features(self) -> np.ndarray:
        """``(R, E, A, k + d)``: shared context and each actor's own, for a reward model."""
        R, E, A, _ = self.contexts.shape
        z = np.broadcast_to(self.z[:, :, None, :], (R, E, A, self.z.shape[-1]))
        return np.concatenate([z, self.contexts], axis=-1)

    def knowledge(self, r: int) -> dict:
        return knowledge(self.model, self.informed[r])


def _ledger_path(folder: Path) -> Path:
    found = ledger_in(folder)
    if found is not None:
        return found
    if runs_only(folder):
        raise EvaluationError(
            f"{folder}: kept runs only (output.keep: runs: runs.csv, no per-event ledger): "
            "evaluate needs every event's logged choice, context and reward; run the study "
            "again with output.keep: events (the default)"
        )
    raise EvaluationError(
        f"{folder}: no {' or '.join(LEDGER_NAMES)}: not a finished result folder "
        f"(evaluate reads the ledger of a study: mission-sim SCENARIO --out {folder})"
    )


def read_scenario(folder: Path) -> Scenario:
    resolved = folder / RESOLVED_SCENARIO_FILE
    if not resolved.is_file():
        raise EvaluationError(
            f"{folder}: no {RESOLVED_SCENARIO_FILE} (evaluate needs the study's resolved "
            "scenario to rebuild its worlds and replay a target in them)"
        )
    try:
        scenario = load_scenario(resolved)
    except ScenarioError as exc:
        raise EvaluationError(f"{exc.problems[0]} (the folder's resolved scenario)") from None
    if scenario.failures.mode != "periodic":
        raise EvaluationError(
            f"{resolved}: failures.mode is {scenario.failures.mode!r}: evaluate needs study "
            "mode (periodic), where the worlds do not depend on the policy; in task mode "
            "a target's choices change which requests arise"
        )
    return scenario


def load_logged(folder: Path, logging: str | None = None) -> LoggedStudy:
    """The logging policy's rows of ``folder`` and its rebuilt world; or EvaluationError."""
    import pandas as pd

    if not folder.is_dir():
        raise EvaluationError(f"{folder}: no such result folder")
    scenario = read_scenario(folder)
    path = _ledger_path(folder)
    from ledger.record import RecordError, verify_once

    try:
        verify_once(path)  # a ledger edited since its study wrote it is not evaluated
    except RecordError as exc:
        raise EvaluationError(str(exc)) from None
    if is_parquet(path):
        from ledger import parquet

        header = list(parquet.read_schema(path).names)
    else:
        header = pd.read_csv(path, nrows=0).columns.tolist()
    needed = [RUN, POLICY, EVENT, SUBTASK, ACTOR, PROBABILITY, REWARD, REGRET, ORACLE_REWARD]
    missing = [c for c in needed if c not in header]
    if missing:
        what = ", ".join(missing)
        why = (
            " (the logged propensity: without it no estimator can reweight the log)"
            if PROBABILITY in missing
            else ""
        )
        raise EvaluationError(f"{path}: the ledger lacks the column(s) {what}{why}")
    model = RequestModel(scenario)
    z_cols = [shared_column(f) for f in scenario.context.shared]
    x_cols = [actor_column(f) for f in model.actor_features]
    absent = [c for c in z_cols + x_cols if c not in header]
    if absent:
        raise EvaluationError(f"{path}: the ledger lacks the context column(s) {', '.join(absent)}")
    if is_parquet(path):
        frame = parquet.read_table(path, columns=needed + z_cols + x_cols).to_pandas()
        for name in (POLICY, SUBTASK, ACTOR):
            frame[name] = frame[name].astype(str)
    else:
        frame = pd.read_csv(
            path,
            usecols=needed + z_cols + x_cols,
            dtype={POLICY: str, SUBTASK: str, ACTOR: str},
            keep_default_na=False,
        )
    frame[PROBABILITY] = checked_probabilities(frame, path, scenario)
    label = _logging_label(frame, path, logging)
    rows = frame[frame[POLICY] == label].sort_values([RUN, EVENT], kind="stable")
    name = next(p.name for p in scenario.policies if p.display == label)
    p = rows[PROBABILITY].to_numpy(dtype=float)
    if (p == 1.0).all():
        raise EvaluationError(
            f"{path}: policy {label!r} ({name}) logged probability 1.0 at every event: it is "
            "deterministic, so its log says nothing about the actors it never chose and every "
            "estimator (IPS, SNIPS, DR, replay) is undefined for a target that would choose "
            "differently; log with a policy of full support (epsilon_greedy, lints, softmax) "
            "and evaluate that folder"
        )
    return _with_world(folder, scenario, model, label, name, rows, z_cols, x_cols, path)


def checked_probabilities(frame, path: Path, scenario: Scenario):
    """The ``probability`` column as numbers, each a propensity; or EvaluationError at
    the first row that is not: text, not finite, not in (0, 1], or not exactly 1 in
    the rows of a policy that always chooses deterministically."""
    import pandas as pd

    from policies import registry

    p = pd.to_numeric(frame[PROBABILITY], errors="coerce").to_numpy(dtype=float)
    bad = ~(np.isfinite(p) & (p > 0) & (p <= 1))
    why = "expected a finite number > 0 and <= 1, the chance the policy chose this actor"
    deterministic = {
        spec.display
        for spec in scenario.policies
        if registry.is_deterministic(registry.get(spec.name))
    }
    fixed = frame[POLICY].isin(deterministic).to_numpy()
    if not bad.any() and (fixed & (p != 1.0)).any():
        bad = fixed & (p != 1.0)
        why = "expected exactly 1: the policy chooses deterministically"
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        row = frame.iloc[i]
        given = frame[PROBABILITY].iloc[i]
        shown = f"{p[i]:g}" if not np.isnan(p[i]) or str(given).strip() == "nan" else repr(given)
        raise EvaluationError(
            f"{path}: policy {row[POLICY]!r} logged probability {shown} "
            f"at run {row[RUN]}, event {row[EVENT]} ({why}): a damaged or edited ledger; "
            f"{int(bad.sum()):,} such row(s), refused before any estimate"
        )
    return p


def _logging_label(frame, path: Path, logging: str | None) -> str:
    labels = list(dict.fromkeys(frame[POLICY].tolist()))
    if logging is not None:
        if logging not in labels:
            raise EvaluationError(
                f"--logging {logging}: no policy of that label in {path} "
                f"(its policies: {', '.join(labels)})"
            )
        return logging
    randomised = frame.groupby(POLICY, sort=False)[PROBABILITY].min() < 1.0
    stochastic = [lab for lab in labels if randomised.get(lab, False)]
    if not stochastic:
        raise EvaluationError(
            f"{path}: no logging policy: every policy here ({', '.join(labels)}) logged "
            "probability 1.0 at every event (deterministic), so the ledger cannot be "
            "reweighted towards another policy; run a study with a randomised logger "
            "(epsilon_greedy, lints, softmax) and evaluate its folder"
        )
    if len(stochastic) > 1:
        raise EvaluationError(
            f"{path}: several randomised policies ({', '.join(stochastic)}): choose the "
            "logging one with --logging LABEL"
        )
    return stochastic[0]


def _with_world(folder, scenario, model, label, name, rows, z_cols, x_cols, path) -> LoggedStudy:
    from mission.engine.lockstep import replay, simulate_block

    runs = sorted(set(rows[RUN].tolist()))
    block = simulate_block(scenario, model, runs)
    if block.available is not None:
        raise EvaluationError(
            f"{path}: a world process of this study makes actors unavailable at times; "
            "off-policy estimates assume every actor can be chosen at every request, so "
            "evaluate refuses it rather than give biased numbers"
        )
    seeds, tape, types, hours, noise = (
        block.seeds,
        block.tape,
        block.types,
        block.hours,
        block.noise,
    )
    R, E = types.shape
    counts = rows.groupby(RUN).size()
    short = counts[counts != E]
    if len(short):
        raise EvaluationError(
            f"{path}: run {short.index[0]} of policy {label!r} has {short.iloc[0]} events, "
            f"expected {E} (the study's requests per run): an incomplete or edited ledger"
        )
    actor_index = {a: i for i, a in enumerate(scenario.actor_names)}
    subtask_index = {s: i for i, s in enumerate(scenario.subtask_names)}
    action = rows[ACTOR].map(actor_index).to_numpy().reshape(R, E)
    subtask = rows[SUBTASK].map(subtask_index).to_numpy().reshape(R, E)
    if (subtask != types).any():
        raise EvaluationError(
            f"{path}: the subtasks of policy {label!r} are not those its scenario's seeds "
            f"give (the ledger is not this folder's study's, or was edited)"
        )
    prof = _proficiency_path(scenario, model, action, subtask)  # (R, E, A)
    expected = tape.base * prof / tape.cost
    contexts = tape.context.copy()
    if model.proficiency_column is not None:
        contexts[..., model.proficiency_column] = prof
    logged_x = rows[x_cols].to_numpy(dtype=float).reshape(R, E, -1)
    chosen = np.take_along_axis(contexts, action[..., None, None], axis=2)[:, :, 0]
    reward = rows[REWARD].to_numpy(dtype=float).reshape(R, E)
    logged_reward = np.take_along_axis(expected, action[..., None], axis=2)[..., 0]
    if not (
        np.allclose(chosen, logged_x, rtol=_RTOL, atol=_ATOL)
        and np.allclose(logged_reward, reward, rtol=_RTOL, atol=_ATOL)
    ):
        raise EvaluationError(
            f"{path}: the contexts or rewards of policy {label!r} differ from the world its "
            f"{RESOLVED_SCENARIO_FILE} rebuilds (another version of mission-sim, or an edited "
            "ledger): refused rather than evaluated against the wrong worlds"
        )
    # the omniscient pass (one vectorised oracle replay) gives informed tables to targets
    informed = list(
        replay(model, tape, types, hours, noise, None, available=block.available).best_counts
    )
    return LoggedStudy(
        folder=folder,
        scenario=scenario,
        model=model,
        label=label,
        name=name,
        runs=runs,
        seeds=seeds,
        action=action,
        pscore=rows[PROBABILITY].to_numpy(dtype=float).reshape(R, E),
        reward=reward,
        regret=rows[REGRET].to_numpy(dtype=float).reshape(R, E),
        oracle=rows[ORACLE_REWARD].to_numpy(dtype=float).reshape(R, E),
        subtask=subtask,
        hours=hours,
        z=tape.policy_z,
        contexts=contexts,
        expected=expected,
        tape=tape,
        noise=noise,
        informed=informed,
    )


def _proficiency_path(
    scenario: Scenario, model: RequestModel, action: np.ndarray, subtask: np.ndarray
) -> np.ndarray:
    """Every actor's proficiency ``(R, E, A)`` before each logged event, on the logger's path."""
    h = scenario.humans
    R, E = action.shape
    prof = np.full((R, model.n_actors, model.n_subtasks), h.proficiency_start)
    out = np.empty((R, E, model.n_actors))
    rr = np.arange(R)
    for e in range(E):
        j, a = subtask[:, e], action[:, e]
        out[:, e] = prof[rr, :, j]
        grown = prof[rr, a, j] + h.proficiency_step
        prof[rr, a, j] = (
            grown if h.proficiency_cap is None else np.minimum(grown, h.proficiency_cap)
        )
    return out
