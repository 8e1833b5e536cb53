"""Selectors (policies): who should a failed robot ask for help?

See :mod:`policies.base` for the protocol and :mod:`policies.registry` for names.
"""

from policies.base import (
    BaseSelector,
    Decision,
    PolicyError,
    Request,
    Selector,
    Setting,
    choose_among,
    scores_of,
)
from policies.registry import describe, get, make, names, register

__all__ = [
    "BaseSelector",
    "Decision",
    "PolicyError",
    "Request",
    "Selector",
    "Setting",
    "choose_among",
    "describe",
    "get",
    "make",
    "names",
    "register",
    "scores_of",
]
