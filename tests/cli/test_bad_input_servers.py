"""A tracking server that does not answer, or is not MLflow: one line within seconds.

The silent server accepts TCP connections (the kernel completes the handshake from its
listen backlog) and never replies, which is what a hung or overloaded server looks like:
the connect probe passes and only the HTTP health check can notice. MLflow's own client
would retry for minutes.
"""

import http.server
import socket
import threading
import time

import pytest

from studies.stores import CONNECT_TIMEOUT_S
from tests.cli.helpers import run_main, tree_state


@pytest.fixture(scope="module")
def silent_server():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(64)
        yield f"http://127.0.0.1:{sock.getsockname()[1]}"


class _Quiet(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # keep stderr for the command's own lines
        pass


@pytest.fixture(scope="module")
def not_mlflow():
    server = http.server.HTTPServer(("127.0.0.1", 0), _Quiet)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}"
    server.shutdown()


COMMANDS = {
    "pareto": ["pareto", "--experiment", "x", "--tracking-uri", "{uri}"],
    "report": ["report", "--experiment", "x", "--out", "out", "--tracking-uri", "{uri}"],
    "ui": ["ui", "--tracking-uri", "{uri}"],
    "sweep": ["sweep", "studies/specs/quickstart.toml", "--tracking-uri", "{uri}"],
}


def _run(argv, uri, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("{uri}", uri) for a in argv]
    if argv[0] == "sweep":
        argv[1] = str(_repo() / argv[1])
    before = tree_state(tmp_path)
    start = time.monotonic()
    outcome = run_main(argv, capsys)
    elapsed = time.monotonic() - start
    assert outcome.code == 2, outcome
    assert len(outcome.error_lines) == 1, outcome.err
    assert "Traceback" not in outcome.err
    assert tree_state(tmp_path) == before
    return outcome.error_lines[0], elapsed


def _repo():
    from pathlib import Path

    return Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_silent_tracking_server_is_one_line_within_seconds(
    name, silent_server, capsys, tmp_path, monkeypatch
):
    line, elapsed = _run(COMMANDS[name], silent_server, capsys, tmp_path, monkeypatch)
    assert f"did not answer within {CONNECT_TIMEOUT_S:.0f} s" in line
    assert elapsed < 4 * CONNECT_TIMEOUT_S


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_a_server_that_is_not_mlflow_is_named(name, not_mlflow, capsys, tmp_path, monkeypatch):
    line, _ = _run(COMMANDS[name], not_mlflow, capsys, tmp_path, monkeypatch)
    assert "does not look like an MLflow server" in line
