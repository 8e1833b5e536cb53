"""Where a study's numbers came from: mission-sim's version, the checkout's commit,
Python and key package versions, the command line, the machine's CPU count and the
start and end time (recorded in ``study.json``, see ``record_invocation``).
"""

from __future__ import annotations

import json
import os
import platform
import subprocess
import sys
import uuid
from datetime import UTC, datetime
from importlib import metadata
from pathlib import Path
from typing import Any

#: distributions whose versions can change a study's numbers or its files
KEY_PACKAGES = (
    "numpy",
    "scipy",
    "pandas",
    "simpy",
    "pydantic",
    "PyYAML",
    "matplotlib",
    "pyarrow",
    "distributed",
)


def version() -> str:
    """mission-sim's installed version ("unknown" when run from a tree not installed)."""
    try:
        return metadata.version("mission-sim")
    except metadata.PackageNotFoundError:
        return "unknown"


def git_commit(where: Path | None = None) -> dict[str, Any] | None:
    """``{"commit": sha, "dirty": bool}`` of the checkout holding mission-sim's code,
    or None when it is not a git checkout or git is missing (an installed wheel)."""
    where = where or Path(__file__).resolve().parent.parent
    if not any((p / ".git").exists() for p in (where, *where.parents)):
        return None
    try:
        sha = subprocess.run(
            ["git", "-C", str(where), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        changed = subprocess.run(
            ["git", "-C", str(where), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": sha, "dirty": bool(changed)} if sha else None


def package_versions() -> dict[str, str]:
    """Installed versions of ``KEY_PACKAGES`` (those not installed are left out)."""
    found = {}
    for name in KEY_PACKAGES:
        try:
            found[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return found


def now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


def invocation(resumed: bool = False) -> dict[str, Any]:
    """What this process is: versions, checkout, command line, machine, start time."""
    from policies import registry

    return {
        "id": uuid.uuid4().hex[:12],
        "mission_sim": version(),
        "git": git_commit(),
        "python": platform.python_version(),
        "implementation": platform.python_implementation(),
        "platform": platform.platform(),
        "packages": package_versions(),
        "plugins": list(registry.plugin_modules()),
        "command": list(sys.argv),
        "cwd": os.getcwd(),
        "cpu_count": os.cpu_count(),
        "pid": os.getpid(),
        "resumed": resumed,
        "started": now(),
        "ended": None,
        "outcome": None,
    }


def record_invocation(manifest: Path, entry: dict[str, Any]) -> None:
    """Append (or, same ``id``, update) ``entry`` in the manifest's ``invocations`` list.

    Best effort: the study's manifest is checked by its scenario fingerprint only,
    and a provenance that cannot be written must not stop a study.
    """
    from ledger.files import atomic_write

    try:
        data = json.loads(manifest.read_text())
        entries = data.setdefault("invocations", [])
        if entries and entries[-1].get("id") == entry["id"]:
            entries[-1] = entry  # this invocation's end
        else:
            entries.append(entry)
        atomic_write(manifest, json.dumps(data, indent=2) + "\n")
    except (OSError, ValueError, AttributeError):
        return
