"""Where a reproduced table came from: the commit and the machine."""

from __future__ import annotations

import contextlib
import os
import platform
import subprocess
from pathlib import Path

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


def cpu_model(cpuinfo: str) -> str | None:
    """The ``model name`` of a ``/proc/cpuinfo`` text, or None when it has none."""
    for line in cpuinfo.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and value.strip():
            return " ".join(value.split())
    return None


def machine_description() -> str:
    """``CPU model, N cores, OS, Python x.y.z`` of this host."""
    model = None
    with contextlib.suppress(OSError):
        model = cpu_model(Path("/proc/cpuinfo").read_text())
    model = model or platform.processor() or platform.machine() or "unknown CPU"
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores, {platform.system()}, Python {platform.python_version()}"


__all__ = ["CHECKOUT", "cpu_model", "git_commit", "machine_description"]
