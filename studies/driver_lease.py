"""One driver per study: a lease (host, pid, heartbeat) in the study's user attributes.

A driver takes the lease before it touches any trial and refreshes it while it runs
(every :data:`HEARTBEAT_S` seconds); a second driver that finds a live lease refuses to
start. A lease is stale once its heartbeat is older than :data:`STALE_AFTER_S`, or at once
when it names a process on this host that no longer exists (so a driver killed on this
host can be resumed immediately).
"""

from __future__ import annotations

import os
import socket
import sys
import time
import uuid
from dataclasses import dataclass
from typing import Any

import optuna

from studies.errors import StudyError

HEARTBEAT_S = 10.0
STALE_AFTER_S = 3 * HEARTBEAT_S
ATTR = "lander_lease"


def _create_time(pid: int) -> float | None:
    """The start time of process ``pid``, or None when there is no such process."""
    from studies.ray_reaper import load_psutil

    psutil = load_psutil()

    try:
        proc = psutil.Process(pid)
        if proc.status() == psutil.STATUS_ZOMBIE:
            return None  # killed, not yet waited for by its parent
        return float(proc.create_time())
    except (psutil.NoSuchProcess, psutil.AccessDenied, psutil.ZombieProcess, ValueError):
        return None


def holder_alive(lease: dict[str, Any], now: float | None = None) -> bool:
    """Whether the driver that wrote ``lease`` may still be running."""
    now = time.time() if now is None else now
    if now - float(lease.get("seen", 0.0)) > STALE_AFTER_S:
        return False
    if lease.get("host") == socket.gethostname():
        started = _create_time(int(lease.get("pid", -1)))
        if started is None:
            return False
        if lease.get("started") is not None and abs(started - float(lease["started"])) > 1.0:
            return False  # the pid was reused by another process
    return True


def describe(lease: dict[str, Any], now: float | None = None) -> str:
    now = time.time() if now is None else now
    ago = max(0.0, now - float(lease.get("seen", now)))
    return f"host {lease.get('host')}, pid {lease.get('pid')}, last seen {ago:.0f} s ago"


@dataclass
class Lease:
    """This process's claim on one study."""

    study: optuna.Study
    token: str
    last: float = 0.0
    lost: bool = False

    @classmethod
    def acquire(cls, study: optuna.Study) -> Lease:
        """Take the study's lease, or raise StudyError naming the driver that holds it."""
        check_free(study)
        lease = cls(study, uuid.uuid4().hex)
        lease._write()
        time.sleep(0.2)  # two drivers that started together: the last writer wins
        now = study.user_attrs.get(ATTR)
        if not isinstance(now, dict) or now.get("token") != lease.token:
            raise StudyError(_held(study, now if isinstance(now, dict) else {}))
        return lease

    def _record(self) -> dict[str, Any]:
        pid = os.getpid()
        return {
            "host": socket.gethostname(),
            "pid": pid,
            "started": _create_time(pid),
            "seen": time.time(),
            "token": self.token,
        }

    def _write(self) -> None:
        self.study.set_user_attr(ATTR, self._record())
        self.last = time.monotonic()

    def refresh(self, force: bool = False) -> None:
        """Renew the heartbeat if it is due; never take back a lease another driver took."""
        if self.lost or (not force and time.monotonic() - self.last < HEARTBEAT_S):
            return
        current = self.study.user_attrs.get(ATTR)
        if isinstance(current, dict) and current.get("token") not in (None, self.token):
            self.lost = True
            print(
                f"warning: study {self.study.study_name!r} was taken over by another driver "
                f"({describe(current)}); this driver finishes its running trials only",
                file=sys.stderr,
            )
            return
        self._write()

    def release(self) -> None:
        if self.lost:
            return
        current = self.study.user_attrs.get(ATTR)
        if isinstance(current, dict) and current.get("token") == self.token:
            self.study.set_user_attr(ATTR, None)


def check_free(study: optuna.Study) -> None:
    """Raise StudyError naming the live driver that holds ``study``, if there is one."""
    current = study.user_attrs.get(ATTR)
    if isinstance(current, dict) and holder_alive(current):
        raise StudyError(_held(study, current))


def _held(study: optuna.Study, lease: dict[str, Any]) -> str:
    return (
        f"study {study.study_name!r} is being run by another driver ({describe(lease)}); "
        f"wait for it to finish, or stop it and run this command again"
    )


__all__ = ["HEARTBEAT_S", "STALE_AFTER_S", "Lease", "check_free", "describe", "holder_alive"]
