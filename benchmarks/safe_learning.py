"""Issue 31's measurements of a conservative policy against the table it replaces.

    python benchmarks/safe_learning.py scenarios/mars_sol.yaml --runs 30 \
        --policy conservative_linucb --policy conservative_linucb:beta=5

``--policy bench_table_deviating:q=0.05`` is the informed table leaving itself at random
in a share q of requests (defined here, not shipped). For each extra policy (``name[:param=value,...]``; a label ``name@label`` tells two
apart), run in the same worlds as ``informed_static`` and ``linucb_hybrid``: the share
of runs whose cumulative reward stays >= (1 - alpha) x the informed table's at every
event from the 50th, the worst ratio, the final regret (mean and 95% interval), and the
share of choices that differ from the table's (the informed table's actor of the
request's subtask type, the first choice of its ranking).
"""

from __future__ import annotations

import argparse

import numpy as np
import yaml
from scipy import stats

import mission
from mission.config.policy_specs import PolicySpec
from policies import BaseSelector, Decision, Request, register

REFERENCES = ("informed_static", "linucb_hybrid")


@register("bench_table_deviating")
class TableDeviating(BaseSelector):
    """informed_static's choice, or with probability ``q`` a uniform other available actor:
    the cheapest exploration there is (it learns nothing), to price exploration itself.

    Parameters:
        q: the chance of leaving the table at a request, default 0.05.
    """

    requires = frozenset({"informed_table"})

    def __init__(self, q: float = 0.05):
        self.q = q

    def select(self, request: Request) -> Decision:
        counts = self.setting.knowledge["informed_table"][request.subtask]
        table = int(np.argmax(np.where(request.available, counts, -np.inf)))
        others = np.flatnonzero(request.available & (np.arange(len(counts)) != table))
        if others.size == 0 or self.rng.random() >= self.q:
            return Decision(table, 1.0 - self.q if others.size else 1.0)
        return Decision(int(self.rng.choice(others)), self.q / others.size)


def spec(text: str) -> PolicySpec:
    name, _, params = text.partition(":")
    name, _, label = name.partition("@")
    values = dict(p.split("=", 1) for p in params.split(",")) if params else {}
    values = {k: yaml.safe_load(v) for k, v in values.items()}
    return PolicySpec(name=name, label=label or None, **values)


def proficiency_before(frame, actor, humans) -> np.ndarray:
    """Each row's proficiency of ``actor`` (per row) for the row's subtask type, before the
    row's own assignment: the start plus a step per earlier assignment of that pair."""
    same = (frame["actor"].astype(str).to_numpy() == actor).astype(float)
    earlier = frame.assign(same=same).groupby(["run", "subtask"], observed=True)["same"].cumsum()
    p = humans.proficiency_start + humans.proficiency_step * (earlier.to_numpy() - same)
    return p if humans.proficiency_cap is None else np.minimum(p, humans.proficiency_cap)


def interval(per_run) -> str:
    """Mean +- the half-width of its 95% t interval."""
    half = stats.t.ppf(0.975, len(per_run) - 1) * per_run.std(ddof=1) / np.sqrt(len(per_run))
    return f"{per_run.mean():10.1f} +- {half:7.1f}"


def after(frame, hours: float) -> str:
    """Each run's regret after ``hours``, as :func:`interval`."""
    late = frame[frame["hours"] > hours]
    return interval(
        late.groupby("run")["regret"].sum().reindex(frame["run"].unique(), fill_value=0)
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--runs", type=int, default=30)
    parser.add_argument("--policy", action="append", default=[], type=spec)
    parser.add_argument("--alpha", type=float, default=0.1)
    parser.add_argument("--from-event", type=int, default=50)
    parser.add_argument(
        "--after-hours", type=float, default=None, help="also the regret after this hour"
    )
    args = parser.parse_args()
    scenario = mission.load_scenario(args.scenario)
    kept = [p for p in scenario.policies if p.name in REFERENCES]
    have = {p.name for p in kept}
    kept += [PolicySpec(name=n) for n in REFERENCES if n not in have]
    scenario = scenario.model_copy(update={"policies": kept + args.policy})
    ledger = mission.run(scenario, runs=args.runs).ledger
    ledger = ledger.sort_values(["policy", "run", "event"])
    by = {str(k): g for k, g in ledger.groupby("policy", observed=True)}
    table = by["informed_static"]
    cum_table = table.pivot(index="run", columns="event", values="reward").cumsum(axis=1)
    # the table's actor per run and subtask type: informed_static's first choice
    first = table.groupby(["run", "subtask"], observed=True)["actor"].agg(
        lambda s: s.value_counts().idxmax()
    )
    table_actor_of = {
        label: first.reindex(list(zip(g["run"], g["subtask"], strict=True))).to_numpy().astype(str)
        for label, g in by.items()
    }
    humans = scenario.humans
    # study mode: the humans' states do not depend on the choices, so the table's actor
    # would have earned, in another policy's run, the table's reward scaled by the
    # proficiency that actor has there instead (the paper's baseline rewards)
    table_prof = proficiency_before(table, table_actor_of["informed_static"], humans)
    print(f"{args.scenario}, {args.runs} runs, ratio threshold {1 - args.alpha:g}")
    print(
        f"{'policy':24} {'runs ok':>8} {'worst':>7} {'final ratio':>11} "
        f"{'own-path ok':>11} {'worst':>7} {'regret':>20} {'off-table':>9}"
        + (f" {'regret after':>20}" if args.after_hours is not None else "")
    )
    for label in [p.display for p in scenario.policies]:
        g = by[label]
        cum = g.pivot(index="run", columns="event", values="reward").cumsum(axis=1)
        ratio = (cum / cum_table).loc[:, args.from_event :]
        ok = (ratio.min(axis=1) >= 1 - args.alpha).mean()
        final = g.groupby("run")["regret"].sum()
        half = stats.t.ppf(0.975, len(final) - 1) * final.std(ddof=1) / np.sqrt(len(final))
        table_actor = table_actor_of[label]
        off = float(np.mean(g["actor"].astype(str).to_numpy() != table_actor))
        own = table["reward"].to_numpy() * proficiency_before(g, table_actor, humans) / table_prof
        cum_own = g.assign(own=own).pivot(index="run", columns="event", values="own").cumsum(axis=1)
        own_ratio = (cum / cum_own).loc[:, args.from_event :]
        own_ok = (own_ratio.min(axis=1) >= 1 - args.alpha).mean()
        print(
            f"{label:24} {ok:8.0%} {ratio.min(axis=1).min():7.3f} "
            f"{ratio.iloc[:, -1].mean():11.3f} {own_ok:11.0%} {own_ratio.min(axis=1).min():7.3f} "
            f"{final.mean():10.1f} +- {half:7.1f} {off:9.1%}"
            + (f" {after(g, args.after_hours)}" if args.after_hours is not None else "")
        )


if __name__ == "__main__":
    main()
