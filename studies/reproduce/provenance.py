"""Where a reproduced table came from: the commit and the machine."""

from __future__ import annotations

import os
import platform
import subprocess
from pathlib import Path

from lander.numerics import cpu_id

CHECKOUT = Path(__file__).resolve().parents[2]
"""The folder the project runs from (a git checkout, or an installed copy)."""


def git_commit(folder: Path = CHECKOUT) -> str:
    """``git rev-parse HEAD`` of ``folder``, with ``(uncommitted changes)`` when its
    tracked files differ from that commit; ``unknown`` outside a git checkout."""
    try:
        head = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=folder,
            capture_output=True,
            text=True,
            timeout=10,
        )
        if head.returncode != 0:
            return "unknown"
        clean = subprocess.run(
            ["git", "diff", "--quiet", "HEAD", "--"], cwd=folder, capture_output=True, timeout=10
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    commit = head.stdout.strip()
    return commit if clean.returncode == 0 else f"{commit} (uncommitted changes)"


def machine_description() -> str:
    """``CPU (vendor family F model M stepping S), N cores, OS, Python x.y.z`` of this
    host: the CPU as precisely as its arithmetic needs (two CPUs of one name can differ)."""
    model = str(cpu_id())
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores, {platform.system()}, Python {platform.python_version()}"


__all__ = ["CHECKOUT", "git_commit", "machine_description"]
