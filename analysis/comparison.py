"""Result folders side by side (``mission-sim compare A B [C ...]``).

Two folders of the same world and seed saw the same worlds run by run: run r of
either has the seed ``SeedSequence(seed, spawn_key=(r,))``, and a policy's own random
stream depends only on its label, so adding or removing policies or runs moves no
other draw. Their policies are then compared *paired*, run by run, exactly as the
policies of one study are (``analysis.paired``). Folders whose worlds differ (another
scenario, another seed, a changed parameter) are compared *unpaired*, with Welch's
t-test, and the output says which design was used and why.

The world is the resolved scenario without the fields that do not change it: the
policies, what they see (``context``: the reward model always uses the model's own
features), the number of runs, the name, the description, the output and analysis
blocks and the executor.
"""

from __future__ import annotations

import json
import math
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from analysis.digest import read_digest
from analysis.figure_files import save
from analysis.paired import (
    METRICS,
    choose_reference,
    colours,
    difference_stats,
    figure_size,
    per_run_differences,
    write_paired_figure,
)
from analysis.runs import t_interval
from ledger.contract import (
    LEDGER_NAMES,
    MANIFEST_FILE,
    POLICY,
    RESOLVED_SCENARIO_FILE,
    RUN,
    SWEEP_FILE,
    ledger_in,
    runs_only,
)

#: resolved-scenario fields that do not change the worlds a run sees
NOT_THE_WORLD = (
    "name",
    "description",
    "policies",
    "context",
    "runs",
    "output",
    "analysis",
    "executor",
)
COMPARE_COLUMNS = (
    "policy",  # the label in the comparison (a label in several folders gets "@folder")
    "folder",
    "design",  # paired or unpaired
    "reference",
    "metric",
    "runs",  # paired: runs both have; unpaired: the policy's runs
    "mean",  # the policy's mean of the metric over its runs
    "mean_diff",  # policy - reference
    "ci_low",
    "ci_high",
    "share_lower",  # paired only: share of runs where the policy is below the reference
    "p",
    "test",  # wilcoxon (paired) or welch (unpaired)
    "note",
)


class CompareError(ValueError):
    """A folder that cannot be compared: the message names it and says why."""


@dataclass(frozen=True)
class Folder:
    path: Path
    name: str
    scenario: dict | None
    runs: pd.DataFrame  # per_run table of its ledger, labels as in the comparison


@dataclass(frozen=True)
class Comparison:
    folders: tuple[Folder, ...]
    design: str  # "paired" or "unpaired"
    why: str
    reference: str
    reference_why: str
    table: pd.DataFrame  # COMPARE_COLUMNS
    runs: pd.DataFrame  # every folder's per-run rows, relabelled

    def csv(self) -> str:
        return self.table.to_csv(index=False, lineterminator="\n")


def check_folder(path: Path) -> None:
    """Raise CompareError unless ``path`` is a study folder with a ledger."""
    if not path.exists():
        raise CompareError(f"{path}: no such result folder")
    if not path.is_dir():
        raise CompareError(f"{path}: a file, not a result folder (give the folder holding it)")
    if (path / SWEEP_FILE).is_file():
        raise CompareError(
            f"{path}: a sweep ({SWEEP_FILE}); compare takes study folders: give its cells, "
            f"e.g. {path}/<cell> {path}/<other cell>"
        )
    if ledger_in(path) is None and not runs_only(path):  # runs.csv: its per-run rows
        raise CompareError(f"{path}: no {' or '.join(LEDGER_NAMES)}: not a result folder")


def _scenario(path: Path) -> dict | None:
    try:
        doc = yaml.safe_load((path / RESOLVED_SCENARIO_FILE).read_text())
    except (OSError, yaml.YAMLError):
        return None
    return doc if isinstance(doc, dict) else None


def _manifest(path: Path) -> dict | None:
    try:
        doc = json.loads((path / MANIFEST_FILE).read_text())
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) else None


def design(folders: Sequence[Folder]) -> tuple[str, str]:
    """("paired" | "unpaired", why), from the folders' resolved scenarios and manifests."""
    missing = [f.name for f in folders if f.scenario is None]
    if missing:
        return "unpaired", (
            f"{', '.join(missing)}: no readable {RESOLVED_SCENARIO_FILE}, so the worlds "
            "cannot be shown to be the same"
        )
    prints = {(_manifest(f.path) or {}).get("fingerprint") for f in folders}
    if len(prints) == 1 and None not in prints:
        return "paired", "same scenario fingerprint (study.json): the same worlds, run by run"
    first = folders[0].scenario
    for f in folders[1:]:
        if f.scenario.get("seed") != first.get("seed"):
            return "unpaired", (
                f"the seeds differ ({folders[0].name}: {first.get('seed')}, "
                f"{f.name}: {f.scenario.get('seed')}), so run r is not the same world"
            )
        keys = sorted(
            k
            for k in set(first) | set(f.scenario)
            if k not in NOT_THE_WORLD and first.get(k) != f.scenario.get(k)
        )
        if keys:
            return "unpaired", (
                f"the worlds differ ({folders[0].name} and {f.name} differ in "
                f"{', '.join(keys)}), so run r is not the same world"
            )
    return "paired", (
        "same world and seed (the scenarios differ at most in policies, what they see "
        "(context), runs, name or analysis): run r is the same world in every folder"
    )


def load_folders(paths: Sequence[Path]) -> list[Folder]:
    """Each folder's per-run table, its policies relabelled where labels repeat.

    Raises CompareError for a folder that is not a study folder; a damaged ledger
    raises ``ledger.checked.LedgerError`` (nothing is compared)."""
    if len(paths) < 2:
        given = ", ".join(map(str, paths)) or "none"
        raise CompareError(f"compare needs at least two result folders (got {len(paths)}: {given})")
    resolved = [p.resolve() for p in paths]
    for i, p in enumerate(resolved):
        if p in resolved[:i]:
            raise CompareError(f"{paths[i]}: given twice; compare different folders")
    for p in paths:
        check_folder(p)
    names = [p.name or str(p) for p in paths]
    if len(set(names)) < len(names):
        names = [str(p) for p in paths]
    digests = [read_digest(p) for p in paths]
    labels = [[str(x) for x in pd.unique(d.runs[POLICY].astype(str))] for d in digests]
    seen: dict[str, int] = {}
    for ls in labels:
        for label in ls:
            seen[label] = seen.get(label, 0) + 1
    folders = []
    for path, name, digest, ls in zip(paths, names, digests, labels, strict=True):
        runs = digest.runs.copy()
        rename = {label: f"{label}@{name}" if seen[label] > 1 else label for label in ls}
        runs[POLICY] = runs[POLICY].astype(str).map(rename)
        runs["folder"] = name
        folders.append(Folder(path, name, _scenario(path), runs))
    return folders


def compare(paths: Sequence[Path], reference: str | None = None, level: float = 0.95) -> Comparison:
    """Compare the policies of result folders; see the module's docstring."""
    folders = load_folders(paths)
    kind, why = design(folders)
    runs = pd.concat([f.runs for f in folders], ignore_index=True)
    order = list(dict.fromkeys(runs[POLICY]))
    runs[POLICY] = pd.Categorical(runs[POLICY], categories=order)
    preferred = reference
    if preferred is None:
        first = folders[0]
        block = (first.scenario or {}).get("analysis") or {}
        ref = block.get("crossover_reference") if isinstance(block, dict) else None
        if ref is not None:
            labels = set(first.runs[POLICY])
            preferred = ref if ref in labels else f"{ref}@{first.name}"
    elif preferred not in order:
        raise CompareError(
            f"--reference {reference!r} is not among the compared policies ({', '.join(order)})"
        )
    ref, ref_why = choose_reference(runs, preferred)
    if reference is not None:
        ref_why = "given with --reference"
    folder_of = dict(zip(runs[POLICY].astype(str), runs["folder"], strict=False))
    rows = []
    if kind == "paired":
        diffs = per_run_differences(runs, ref)
        for policy, group in diffs.groupby(POLICY, observed=True, sort=True):
            for metric, column in METRICS:
                if metric not in group:
                    continue
                mine = runs.loc[runs[POLICY] == policy, column].to_numpy(float)
                rows.append(
                    {
                        "policy": str(policy),
                        "folder": folder_of[str(policy)],
                        "design": kind,
                        "reference": ref,
                        "metric": metric,
                        "runs": len(group),
                        "mean": float(mine.mean()),
                        **difference_stats(group[metric].to_numpy(float), level),
                        "test": "wilcoxon",
                    }
                )
        for row in rows:
            row["p"] = row.pop("wilcoxon_p")
    else:
        for policy in order:
            if policy == ref:
                continue
            for metric, column in METRICS:
                if column not in runs.columns:
                    continue  # tasks completed: not in a folder's per-run table
                a = runs.loc[runs[POLICY] == policy, column].to_numpy(float)
                b = runs.loc[runs[POLICY] == ref, column].to_numpy(float)
                rows.append(
                    {
                        "policy": policy,
                        "folder": folder_of[policy],
                        "design": kind,
                        "reference": ref,
                        "metric": metric,
                        "runs": len(a),
                        "mean": float(a.mean()),
                        **welch(a, b, level),
                        "share_lower": math.nan,
                        "test": "welch",
                    }
                )
    table = pd.DataFrame(rows, columns=list(COMPARE_COLUMNS))
    return Comparison(tuple(folders), kind, why, ref, ref_why, table, runs)


def welch(a: np.ndarray, b: np.ndarray, level: float = 0.95) -> dict:
    """mean(a) - mean(b), its Welch-Satterthwaite t interval and Welch's p
    (``scipy.stats.ttest_ind(equal_var=False)``)."""
    nan = math.nan
    if len(a) < 2 or len(b) < 2:
        diff = float(a.mean() - b.mean()) if len(a) and len(b) else nan
        return {"mean_diff": diff, "ci_low": nan, "ci_high": nan, "p": nan, "note": "too few runs"}
    diff = float(a.mean() - b.mean())
    if a.var() == 0 and b.var() == 0:
        note = "identical" if diff == 0 else "no spread"
        return {"mean_diff": diff, "ci_low": diff, "ci_high": diff, "p": nan, "note": note}
    from scipy import stats  # here, where a test is made: a second of CPU to import

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        result = stats.ttest_ind(a, b, equal_var=False)
    low, high = result.confidence_interval(level)
    return {
        "mean_diff": diff,
        "ci_low": float(low),
        "ci_high": float(high),
        "p": float(result.pvalue),
        "note": "",
    }


def write_compare_figure(out_dir: str | Path, result: Comparison) -> list[Path]:
    """``out_dir/figures/compare.png/.svg``: paired differences from the reference, or
    (unpaired) each policy's per-run values with mean and 95% CI."""
    title = f"{' vs '.join(f.name for f in result.folders)}: {result.design}"
    if result.design == "paired":
        return write_paired_figure(
            out_dir,
            result.runs,
            result.reference,
            name="compare",
            title=f"{title}, per-run differences from {result.reference}",
        )
    return _values_figure(Path(out_dir), result.runs, f"{title} (Welch): per-run values")


def _values_figure(out_dir: Path, runs: pd.DataFrame, title: str) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policies = [str(p) for p in runs[POLICY].cat.categories]
    colour = colours(policies)
    rng = np.random.default_rng(0)
    metrics = [(m, c) for m, c in METRICS if c in runs.columns]
    fig, axes = plt.subplots(
        1, len(metrics), figsize=figure_size(policies, len(metrics)), squeeze=False
    )
    for ax, (metric, column) in zip(axes[0], metrics, strict=True):
        for i, policy in enumerate(policies):
            values = runs.loc[runs[POLICY] == policy, column].to_numpy(float)
            ax.scatter(
                values, i + rng.uniform(-0.22, 0.22, len(values)), s=8, alpha=0.5, lw=0,
                color=colour[policy],
            )  # fmt: skip
            mean, low, high = t_interval(values)
            if np.isfinite(low):
                ax.errorbar(mean, i, xerr=[[mean - low], [high - mean]], fmt="o", ms=4, color="k")
        positive = runs[column].to_numpy(float)
        if len(positive) and np.nanmin(positive) > 0:
            ax.set_xscale("log")  # static tables' regret sits far below the others'
        ax.set_yticks(range(len(policies)), policies)
        ax.set_ylim(len(policies) - 0.5, -0.5)
        label = "final cumulative regret" if metric == "final_cum_regret" else "total reward"
        ax.set_xlabel(f"{label}, per run")
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return save(fig, out_dir / "figures", "compare")


def runs_per_folder(result: Comparison) -> dict[str, int]:
    return {f.name: int(f.runs[RUN].nunique()) for f in result.folders}
