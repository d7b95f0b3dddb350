"""Running a server (MLflow UI, optuna-dashboard) as a child that never outlives us.

The child gets its own process group, so that one signal reaches the server and every
worker it forks. SIGTERM, SIGHUP and Ctrl-C on ``lander`` stop the whole group; on Linux
the child also gets SIGTERM if ``lander`` itself is killed (``PR_SET_PDEATHSIG``).
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Sequence
from types import FrameType

from studies.errors import StudyError

_PR_SET_PDEATHSIG = 1
STOP_GRACE_S = 10.0
"""How long the server may take to stop after SIGTERM before it is killed."""


def _die_with_parent() -> None:  # runs in the child, between fork and exec
    if sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def check_port_free(number: int) -> None:
    """Fail in one line when 127.0.0.1:PORT is taken (before starting any server)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        try:
            sock.bind(("127.0.0.1", number))
        except OSError as exc:
            why = "in use" if exc.errno == errno.EADDRINUSE else (exc.strerror or str(exc))
            raise StudyError(
                f"--port {number}: 127.0.0.1:{number} is {why}; pick another"
            ) from None


def stop_group(proc: subprocess.Popen[bytes]) -> None:
    """SIGTERM the child's process group, then SIGKILL what is left after the grace time."""
    for sig, wait_s in ((signal.SIGTERM, STOP_GRACE_S), (signal.SIGKILL, 5.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait_s)
        except subprocess.TimeoutExpired:
            continue
        # The leader is gone; make sure its workers went with it.
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        return


READY_TIMEOUT_S = 300.0
"""How long to wait for a server's first answer before saying it has not answered yet."""


def _announce_when_ready(url: str, shown: str, proc: subprocess.Popen[bytes]) -> None:
    """Print ``ready: SHOWN`` once ``url`` answers (any HTTP status), so the user knows when
    to open it."""
    import urllib.error
    import urllib.request

    deadline = time.monotonic() + READY_TIMEOUT_S
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            with urllib.request.urlopen(url, timeout=2.0):
                pass
        except urllib.error.HTTPError:
            pass  # it answers; the status is the page's business
        except OSError:
            time.sleep(0.5)
            continue
        print(f"ready: {shown}", flush=True)
        return
    if proc.poll() is None:
        print(f"{url} has not answered after {READY_TIMEOUT_S:.0f} s; still waiting", flush=True)


def run_server(
    cmd: Sequence[str], ready_url: str | None = None, shown_url: str | None = None
) -> int:
    """Run ``cmd`` until it exits or we are told to stop; returns its exit status.

    Args:
        cmd: the server's command line.
        ready_url: if given, a line ``ready: SHOWN_URL`` is printed once it first answers.
        shown_url: the address to show in that line (default ``ready_url``).

    Returns 0 when stopped by SIGTERM/SIGHUP or Ctrl-C (stopping is what the user asked
    for), else the server's own exit status.
    """
    sys.stdout.flush()
    proc = subprocess.Popen(list(cmd), start_new_session=True, preexec_fn=_die_with_parent)
    if ready_url is not None:
        shown = shown_url or ready_url
        threading.Thread(
            target=_announce_when_ready, args=(ready_url, shown, proc), daemon=True
        ).start()
    stopped = False

    def forward(signum: int, frame: FrameType | None) -> None:
        nonlocal stopped
        stopped = True
        raise KeyboardInterrupt

    previous = {s: signal.signal(s, forward) for s in (signal.SIGTERM, signal.SIGHUP)}
    try:
        code = proc.wait()
    except KeyboardInterrupt:
        stopped = True
        code = 0
    finally:
        stop_group(proc)
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0 if stopped else code


__all__ = ["STOP_GRACE_S", "check_port_free", "run_server", "stop_group"]
