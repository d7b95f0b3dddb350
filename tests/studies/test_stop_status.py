"""A command that a stop ended exits 128 + the signal, as a shell reports it and as
schedulers (Slurm, Kubernetes, systemd) read it: Ctrl-C 130, SIGTERM 143, SIGHUP 129."""

from __future__ import annotations

import signal

import pytest

from studies.engine.signals import stop_acted_on, stop_signals_raise, stop_status


@pytest.mark.parametrize(
    ("signum", "status"), [(signal.SIGHUP, 129), (signal.SIGTERM, 143), (signal.SIGINT, 130)]
)
def test_a_stop_exits_128_plus_its_signal(signum, status) -> None:
    with pytest.raises(KeyboardInterrupt), stop_signals_raise():
        signal.raise_signal(signum)
    stop_acted_on()
    assert stop_status() == status
    # read once: a KeyboardInterrupt with no signal behind it is a Ctrl-C
    assert stop_status() == 130
