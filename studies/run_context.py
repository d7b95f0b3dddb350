"""The context tags of every MLflow run the studies write: who ran what, from which commit.

MLflow's own clients tag a run with its user, its source and the git commit it ran from
(``mlflow.user``, ``mlflow.source.name``, ``mlflow.source.type``,
``mlflow.source.git.commit``); its UI shows them and a reader of an old study needs them
first. The studies create runs with ``MlflowClient.create_run``, which adds none, and
often in Ray workers, whose command line is Ray's. So the ``lander`` command records its
own context once, in :data:`SOURCE_VAR` (:func:`record_source`), which a local Ray's
workers inherit and a joined cluster's get in the job's runtime environment
(``studies.engine.ray_runtime``), and :func:`run_tags` gives every run these tags beside
the arithmetic's (:mod:`lander.numerics`).
"""

from __future__ import annotations

import getpass
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from lander import numerics

SOURCE_VAR = "LANDER_RUN_SOURCE"
"""JSON of the command's context: ``user``, ``command``, ``commit``."""

CHECKOUT = Path(__file__).resolve().parents[1]
"""The folder the project runs from (a git checkout, or an installed copy)."""

TAG_USER = "mlflow.user"
TAG_SOURCE_NAME = "mlflow.source.name"
TAG_SOURCE_TYPE = "mlflow.source.type"
TAG_GIT_COMMIT = "mlflow.source.git.commit"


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


def _user() -> str:
    try:
        return getpass.getuser()
    except (OSError, KeyError):  # no name for this uid (a container's, say)
        return "unknown"


_PASSWORD = re.compile(r"(://[^/:@\s]*:)[^@\s]*@")


def record_source(command: str) -> dict[str, str]:
    """Record this process's context for the runs it and its workers create (the
    ``lander`` command calls it once, at its start); returns it. A password in a URL of
    the command line (``postgresql://user:secret@host``) is recorded as ``***``."""
    command = _PASSWORD.sub(r"\1***@", command)
    source = {"user": _user(), "command": command, "commit": git_commit()}
    os.environ[SOURCE_VAR] = json.dumps(source)
    return source


def source() -> dict[str, str]:
    """The recorded context, or this process's own where none was recorded (a library
    user's script): its user, ``sys.argv`` and the checkout's commit."""
    recorded = os.environ.get(SOURCE_VAR)
    if recorded:
        try:
            value = json.loads(recorded)
            if isinstance(value, dict):
                return {str(k): str(v) for k, v in value.items()}
        except ValueError:
            pass
    command = " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]) if sys.argv else "python"
    return {"user": _user(), "command": command, "commit": git_commit()}


def context_tags() -> dict[str, str]:
    """MLflow's context tags for a run (the git commit left out outside a checkout)."""
    s = source()
    tags = {TAG_USER: s["user"], TAG_SOURCE_NAME: s["command"], TAG_SOURCE_TYPE: "LOCAL"}
    commit = s.get("commit", "unknown")
    if commit != "unknown":
        tags[TAG_GIT_COMMIT] = commit.split(" ", 1)[0]
        tags["lander.git.dirty"] = str(commit.endswith("(uncommitted changes)")).lower()
    return tags


def run_tags() -> dict[str, str]:
    """Every run's own tags: the context and the arithmetic (:mod:`lander.numerics`)."""
    return {**context_tags(), **numerics.in_force().tags()}


__all__ = [
    "CHECKOUT",
    "SOURCE_VAR",
    "TAG_GIT_COMMIT",
    "TAG_SOURCE_NAME",
    "TAG_SOURCE_TYPE",
    "TAG_USER",
    "context_tags",
    "git_commit",
    "record_source",
    "run_tags",
    "source",
]
