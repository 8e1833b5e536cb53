"""Deprecated location of the lockstep engine: use ``mission.engine.lockstep``."""

from __future__ import annotations

from mission.engine.lockstep import run_block

__all__ = ["run_block"]
