"""Helpers for tests that drive a study in a subprocess and signal it."""

from __future__ import annotations

import os
import subprocess
import time
from pathlib import Path

from ledger.contract import PART_GLOB, PARTS_DIR


def wait_for_parts(out: Path, proc: subprocess.Popen, at_least: int) -> int:
    """Wait until ``out`` holds ``at_least`` committed parts; their count."""
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        parts = list((out / PARTS_DIR).glob(PART_GLOB)) if (out / PARTS_DIR).exists() else []
        if len(parts) >= at_least:
            return len(parts)
        assert proc.poll() is None, f"study ended before the signal: {proc.communicate()}"
        time.sleep(0.02)
    raise AssertionError("no parts appeared")


def group_gone(pgid: int, timeout: float = 10.0) -> bool:
    """Whether every process of the group ``pgid`` has exited within ``timeout``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            os.killpg(pgid, 0)
        except ProcessLookupError:
            return True
        time.sleep(0.05)
    return False
