"""Deprecated location of the lockstep engine: use ``mission.engine.lockstep``."""

from __future__ import annotations

from mission.engine.lockstep import replay, run_block

__all__ = ["replay", "run_block"]
