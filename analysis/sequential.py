"""How many runs a study needs before its answer is known (``analysis.sequential``).

A study that looks at its paired differences after every block of runs and stops once
their 95% intervals are narrow enough looks many times: with a fixed-sample t interval
at each look, the chance that some look excludes the true difference is far above 5%
(tests/test_sequential.py measures it). The interval here is an asymptotic confidence
sequence (Waudby-Smith, Wu, Ramdas, Karampatziakis and Howard, "Time-uniform central
limit theory and asymptotic confidence sequences", Annals of Statistics 2024;
the normal-mixture boundary of Howard, Ramdas, McAuliffe and Sekhon, Annals of
Statistics 2021): with probability about 95% it holds the true mean at every number of
runs at once, so a rule that stops at any look keeps its coverage. Its width is
scaled by the ratio of the t and normal quantiles for the runs so far (a stated
small-sample correction, ``sequence_half_width``), since the standard deviation is
estimated from those runs.

The rule is applied to the runs in run order, a block at a time, so the runs it keeps
are the first ``n`` whatever ``--jobs`` was; and since run ``i``'s worlds depend on its
index only, the first ``n`` runs of a study of ``runs`` runs are the runs a study that
stopped at ``n`` makes. It is written once, here: the study runner stops a study (each
sweep cell) on it as runs commit (``stop:``, ``mission.study.stopping``), and the
analysis computes sweep.csv's ``runs_needed`` with it (``analysis.regimes.stop_of``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def mixture_rho(alpha: float, target_runs: int) -> float:
    """The mixture's width parameter that makes the sequence narrowest near
    ``target_runs`` runs (as Waudby-Smith et al. tune it)."""
    log_term = -2.0 * math.log(alpha)
    return math.sqrt((log_term + math.log(log_term + 1.0)) / max(target_runs, 1))


def cs_half_width(
    sd: np.ndarray | float, n: np.ndarray | float, alpha: float = 0.05, rho: float = 1.0
) -> np.ndarray | float:
    """Half-width of the asymptotic confidence sequence of a mean after ``n`` values of
    standard deviation ``sd``: ``sd * sqrt(2 (n rho^2 + 1) / (n^2 rho^2) * log(sqrt(n
    rho^2 + 1) / alpha))``."""
    n = np.asarray(n, dtype=float)
    r2 = rho * rho
    return np.asarray(sd) * np.sqrt(
        2.0 * (n * r2 + 1.0) / (n * n * r2) * np.log(np.sqrt(n * r2 + 1.0) / alpha)
    )


def sequence_half_width(
    sd: np.ndarray | float, n: np.ndarray | float, alpha: float = 0.05, rho: float = 1.0
) -> np.ndarray | float:
    """``cs_half_width`` with a small-sample correction: times ``t(n - 1) / z``, the
    ratio of the t and normal quantiles at ``1 - alpha / 2``, which tends to 1 as runs
    accumulate (so the sequence stays asymptotically valid) and makes up for ``sd``
    being estimated from few runs. Without it, looks after 4, 6, ..., 60 runs excluded
    the true mean of normal sequences somewhere in 10.2% of them; with it 4.8%
    (tests/test_sequential.py)."""
    from scipy import special

    from analysis.runs import t_quantile

    ratio = np.asarray(t_quantile(1 - alpha / 2, np.asarray(n, dtype=float) - 1)) / float(
        special.ndtri(1 - alpha / 2)
    )
    return cs_half_width(sd, n, alpha, rho) * ratio


@dataclass(frozen=True)
class Stop:
    """Where the rule stops one cell: after ``runs`` runs, and why."""

    runs: int  # runs needed (all of them when the half-width was never reached)
    reached: bool  # every half-width <= the target at ``runs``
    half_width: float  # the widest of the differences' half-widths at ``runs``
    target: float  # the half-width asked for at ``runs`` (relative: times the mean)

    def reason(self) -> str:
        if self.reached:
            return f"every paired half-width <= {self.target:.4g} after {self.runs} runs"
        return (
            f"not reached in {self.runs} runs (widest half-width {self.half_width:.4g}, "
            f"target {self.target:.4g})"
        )


def looks(total: int, min_runs: int, block: int) -> list[int]:
    """The runs after which the rule looks: ``min_runs``, then every ``block`` runs, and
    the last of ``total`` (at least 2 runs: a standard deviation needs them)."""
    at = list(range(max(min_runs, 2), total + 1, max(block, 1)))
    if total >= 2 and (not at or at[-1] != total):
        at.append(total)
    return at


def _at_look(
    d: np.ndarray,
    n: int,
    half_width: float,
    rho: float,
    relative_to: np.ndarray | None,
    alpha: float,
) -> Stop:
    """The rule after the first ``n`` runs of ``d`` (runs x comparisons)."""
    sd = d[:n].std(axis=0, ddof=1)
    widths = sequence_half_width(sd, n, alpha, rho)
    widest = float(np.max(widths)) if widths.size else 0.0
    target = half_width
    if relative_to is not None:
        target = half_width * abs(float(np.mean(relative_to[:n])))
    return Stop(n, bool(widest <= target), widest, target)


def stopping_point(
    differences: np.ndarray,
    half_width: float,
    min_runs: int,
    block: int,
    relative_to: np.ndarray | None = None,
    alpha: float = 0.05,
) -> Stop:
    """The first look (``min_runs``, then every ``block`` runs, and the last run) at
    which every column of ``differences`` (runs x comparisons, in run order) has a
    confidence-sequence half-width <= ``half_width``; ``relative_to`` (the reference's
    per-run values): the target is ``half_width`` times the absolute value of the
    reference's running mean."""
    d = np.asarray(differences, dtype=float)
    if d.ndim == 1:
        d = d[:, None]
    total = len(d)
    rho = mixture_rho(alpha, min_runs)
    last = Stop(total, False, math.inf, half_width)
    for n in looks(total, min_runs, block):
        last = _at_look(d, n, half_width, rho, relative_to, alpha)
        if last.reached:
            return last
    return Stop(total, False, last.half_width, last.target)


def rule_stop(
    values: np.ndarray,
    names: list[str],
    preferred: str | None,
    lower_is_better: bool,
    half_width: float,
    min_runs: int,
    block: int,
    relative: bool = False,
    alpha: float = 0.05,
) -> Stop:
    """``stopping_point`` of the paired differences of every policy from the reference,
    ``values`` being runs x policies (``names``) of the primary metric in run order.

    The reference is ``preferred`` (``analysis.crossover_reference``) when the study
    runs it; else the best policy by the mean of the runs seen at each look (a look
    never sees later runs, which is what lets a study stop there and keep the same
    answer: ``stop:``, ``mission.study.stopping``).
    """
    v = np.asarray(values, dtype=float)
    if preferred in names:
        ref = names.index(preferred)
        others = [i for i in range(len(names)) if i != ref]
        return stopping_point(
            v[:, others] - v[:, [ref]],
            half_width,
            min_runs,
            block,
            v[:, ref] if relative else None,
            alpha,
        )
    total = len(v)
    rho = mixture_rho(alpha, min_runs)
    last = Stop(total, False, math.inf, half_width)
    for n in looks(total, min_runs, block):
        means = v[:n].mean(axis=0)
        ref = int(np.argmin(means) if lower_is_better else np.argmax(means))
        others = [i for i in range(len(names)) if i != ref]
        d = v[:n, others] - v[:n, [ref]]
        last = _at_look(d, n, half_width, rho, v[:n, ref] if relative else None, alpha)
        if last.reached:
            return last
    return Stop(total, False, last.half_width, last.target)
