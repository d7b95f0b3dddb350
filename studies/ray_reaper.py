"""Watchdog for a local Ray started by a sweep driver: ``python -m studies.ray_reaper PID DIR``.

``ray.init`` starts a local Ray whose processes (GCS, raylet, agents, workers) a normal
exit shuts down. A driver killed with SIGKILL cannot, and some of them stay alive. The
driver therefore starts this small detached process, which polls the driver every second
and, once it is gone, kills every process of that Ray session (its command line mentions
the session folder ``DIR``, or it holds a file open in it), then exits.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path
from typing import Any

POLL_S = 1.0


def load_psutil() -> Any:
    """psutil (a dependency of the project; imported late to keep start-up cheap)."""
    import psutil

    return psutil


def _alive(pid: int, started: float | None) -> bool:
    psutil = load_psutil()

    try:
        proc = psutil.Process(pid)
        if started is not None and abs(proc.create_time() - started) > 1.0:
            return False  # the pid now belongs to another process
        return proc.status() != psutil.STATUS_ZOMBIE
    except (psutil.NoSuchProcess, psutil.AccessDenied):
        return False


def session_processes(session_dir: str) -> list[Any]:
    """Processes (other than this one) of the Ray session ``session_dir``.

    A process belongs to it when its command line mentions the folder (GCS, raylet,
    monitors) or it holds a file open inside it: Ray's agents and workers rename their
    process title (``ray::DashboardAgent``) but keep their log files open there.
    """
    import os
    import re

    psutil = load_psutil()
    folder = session_dir.rstrip(os.sep)
    inside = folder + os.sep
    # the folder itself, not a sibling that starts with its name (session_1, session_10)
    mentioned = re.compile(re.escape(folder) + r"(?=$|[\s/'\",;:=])")

    found = []
    for proc in psutil.process_iter(["pid", "cmdline"]):
        if proc.info["pid"] == os.getpid():
            continue
        cmdline = " ".join(proc.info["cmdline"] or [])
        try:
            if mentioned.search(cmdline) or any(
                f.path == folder or f.path.startswith(inside) for f in proc.open_files()
            ):
                found.append(proc)
        except psutil.Error:
            continue
    return found


def reap(session_dir: str, rounds: int = 5) -> int:
    """Kill the session's processes (a few rounds: some start others); return how many."""
    psutil = load_psutil()

    killed = 0
    for _ in range(rounds):
        procs = session_processes(session_dir)
        if not procs:
            break
        for proc in procs:
            try:
                proc.kill()
                killed += 1
            except psutil.Error:
                pass
        psutil.wait_procs(procs, timeout=3.0)
    return killed


def watch(driver_pid: int, session_dir: str, started: float | None = None) -> int:
    while _alive(driver_pid, started):
        time.sleep(POLL_S)
    time.sleep(POLL_S)  # a driver that exits normally shuts its Ray down itself
    return reap(session_dir)


def start_reaper(driver_pid: int, session_dir: str) -> subprocess.Popen[bytes]:
    """Start the watchdog as its own session, so that a kill of the driver's group spares it."""
    return subprocess.Popen(
        [sys.executable, "-m", "studies.ray_reaper", str(driver_pid), session_dir],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
        close_fds=True,
        cwd=str(Path(__file__).resolve().parent.parent),
    )


def main(argv: list[str] | None = None) -> int:
    psutil = load_psutil()

    args = sys.argv[1:] if argv is None else argv
    if len(args) != 2 or not args[0].isdigit():
        print("usage: python -m studies.ray_reaper DRIVER_PID SESSION_DIR", file=sys.stderr)
        return 2
    pid, session_dir = int(args[0]), args[1]
    try:
        started: float | None = psutil.Process(pid).create_time()
    except psutil.Error:
        started = None
    watch(pid, session_dir, started)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
