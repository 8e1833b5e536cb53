"""Off-policy evaluation from ledgers: estimators, the replay method, OBP export.

numpy/scipy only, and no import of the simulator or the policies: the caller hands
in arrays (the logged actions, propensities and outcomes, the target's action
probabilities, a reward model's predictions) or, for replay, duck-typed targets.
``mission-sim evaluate`` (``mission.evaluate``) builds those from a result folder
and judges every estimate against the simulated truth; see docs/ope.md.
"""

from __future__ import annotations

from analysis.ope.estimators import (
    BOOTSTRAP,
    CLIP,
    ESTIMATORS,
    Estimate,
    bootstrap_interval,
    estimate,
    importance_weights,
    kish_ess,
    overflowing_weight,
    ridge_reward_model,
    run_sums,
)
from analysis.ope.obp import from_obp, to_obp
from analysis.ope.replay import FixedChoices, ReplayResult, ReplayTarget, draw_choices, replay

#: which estimators apply to which kind of target
APPLIES = {
    "DM": "fixed",
    "IPS": "fixed",
    "SNIPS": "fixed",
    "clipped_IPS": "fixed",
    "DR": "fixed",
    "replay": "fixed and learning",
}

__all__ = [
    "APPLIES",
    "BOOTSTRAP",
    "CLIP",
    "ESTIMATORS",
    "Estimate",
    "FixedChoices",
    "ReplayResult",
    "ReplayTarget",
    "bootstrap_interval",
    "draw_choices",
    "estimate",
    "from_obp",
    "importance_weights",
    "kish_ess",
    "overflowing_weight",
    "replay",
    "ridge_reward_model",
    "run_sums",
    "to_obp",
]
