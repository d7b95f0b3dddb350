"""The Ray reaper finds the processes of its own session folder only, never those of a
sibling folder whose name starts with the same characters (``session_1``, ``session_10``):
it kills what it finds."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from studies.ray_reaper import session_processes

HOLD = "import sys, time; f = open(sys.argv[1], 'w'); f.write('x'); f.flush(); time.sleep(60)"
MENTION = "import time; time.sleep(60)"


@pytest.fixture
def sessions(tmp_path: Path) -> Iterator[dict[str, subprocess.Popen[bytes]]]:
    """Processes tied to ``session_1`` and to its sibling ``session_10``: one of each holds
    a log file open inside its folder, one of each names the folder on its command line."""
    procs: dict[str, subprocess.Popen[bytes]] = {}
    for name in ("session_1", "session_10"):
        folder = tmp_path / name / "logs"
        folder.mkdir(parents=True)
        procs[f"{name}/file"] = subprocess.Popen(
            [sys.executable, "-c", HOLD, str(folder / "a.log")]
        )
        procs[f"{name}/cmdline"] = subprocess.Popen(
            [sys.executable, "-c", MENTION, f"--temp-dir={tmp_path / name}"]
        )
    deadline = time.monotonic() + 20
    while not all((tmp_path / n / "logs" / "a.log").exists() for n in ("session_1", "session_10")):
        assert time.monotonic() < deadline, "the helper processes did not start"
        time.sleep(0.05)
    time.sleep(0.2)  # the files are open once written
    yield procs
    for proc in procs.values():
        proc.kill()
        proc.wait()


def test_a_sibling_sessions_processes_are_not_the_sessions(sessions, tmp_path) -> None:
    found = {p.pid for p in session_processes(str(tmp_path / "session_1"))}
    assert found == {sessions["session_1/file"].pid, sessions["session_1/cmdline"].pid}
    # a trailing separator names the same folder
    again = {p.pid for p in session_processes(f"{tmp_path / 'session_1'}/")}
    assert again == found
