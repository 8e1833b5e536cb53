"""The evaluation figure: each estimator's estimate +- 95% CI against the truth.

Left: the whole folder's estimate of the target's mean reward per event, one row
per estimator, with the truth (the target replayed in the same worlds) as a line,
and, for a fixed target, its value on the logger's path (what per-decision
estimators aim at when rewards depend on past choices) as a dashed line.
Right: over independent groups of runs, each group's error (estimate - truth),
with the estimator's coverage of its interval in the label.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from analysis.figure_files import save  # noqa: E402


def estimate_figure(
    rows: Sequence[tuple[str, float, float, float]],
    truth: float,
    out_stem: Path,
    title: str,
    myopic: float | None = None,
    group_errors: dict[str, np.ndarray] | None = None,
    coverage: dict[str, float] | None = None,
) -> list[Path]:
    """Write ``out_stem``.png and .svg; ``rows`` are (estimator, value, lo, hi)."""
    panels = 2 if group_errors else 1
    fig, axes = plt.subplots(
        1, panels, figsize=(5.2 * panels, 0.55 * len(rows) + 1.8), squeeze=False
    )
    ax = axes[0, 0]
    y = np.arange(len(rows))[::-1]
    names = [r[0] for r in rows]
    values = np.array([r[1] for r in rows])
    lo = np.array([r[2] for r in rows])
    hi = np.array([r[3] for r in rows])
    ax.errorbar(
        values,
        y,
        xerr=[values - lo, hi - values],
        fmt="o",
        color="#1f5fa8",
        capsize=4,
        label="estimate, 95% CI",
    )
    ax.axvline(truth, color="#c0392b", lw=1.5, label=f"truth {truth:.3f}")
    if myopic is not None and np.isfinite(myopic):
        ax.axvline(
            myopic, color="#7f8c8d", lw=1.2, ls="--", label=f"on the logged path {myopic:.3f}"
        )
    ax.set_yticks(y, names)
    ax.set_xlabel("mean reward per event")
    ax.set_title("whole folder", fontsize=10)
    ax.legend(fontsize=7, loc="best")
    if group_errors:
        bx = axes[0, 1]
        for k, name in enumerate(names):
            err = group_errors.get(name)
            if err is None:
                continue
            jitter = np.linspace(-0.2, 0.2, len(err)) if len(err) > 1 else np.zeros(1)
            bx.plot(err, np.full(len(err), y[k]) + jitter, ".", alpha=0.4, color="#1f5fa8")
            bx.plot([err.mean()], [y[k]], "D", color="black", ms=5)
        bx.axvline(0.0, color="#c0392b", lw=1.5)
        labels = [
            f"{n} ({100 * coverage[n]:.0f}%)" if coverage and n in coverage else n for n in names
        ]
        bx.set_yticks(y, labels)
        bx.set_xlabel("error per group (estimate - truth); diamond: bias")
        bx.set_title("groups of runs (CI coverage)", fontsize=10)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out_stem = Path(out_stem)
    return save(fig, out_stem.parent, out_stem.name)
