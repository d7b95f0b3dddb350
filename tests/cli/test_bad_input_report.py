"""Bad input to ``lander report``, ``lander dashboard`` and ``lander pareto``: exit 2, one
error line naming the problem, no traceback, nothing created or changed on disk."""

import socket
import time

import optuna
import pytest

from tests.cli.helpers import run_main, tree_state
from tests.studies.test_pareto import make_store

MASKED = "postgresql://u:***@127.0.0.1:9/db"


@pytest.fixture(scope="module")
def stores(tmp_path_factory):
    """A tracking store with experiment 'grid' (counted runs) and 'pg' (its trial runs
    keep a masked PostgreSQL storage), and an Optuna storage with study 'known'."""
    root = tmp_path_factory.mktemp("stores")
    uri, _, _ = make_store(root)
    make_store(root, "pg", {"lander.study": "pg", "lander.optuna_storage": MASKED})
    optuna.create_study(study_name="known", storage=f"sqlite:///{root}/optuna.db")
    return {
        "uri": uri,
        "storage": f"sqlite:///{root}/optuna.db",
        "file": str(root / "mlflow.db"),
        "root": root,
    }


@pytest.fixture(scope="module")
def busy_port():
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen()
        yield sock.getsockname()[1]


P = ["pareto", "--experiment", "grid", "--tracking-uri", "{uri}"]
R = ["report", "--experiment", "grid", "--tracking-uri", "{uri}", "--out", "rep"]
CASES = {
    "report unknown option": (
        ["report", "--experiment", "grid", "--tracking-uri", "{uri}", "--out", "rep", "--all"],
        "lander report: error: unrecognized arguments: --all (see lander report --help)",
    ),
    "pareto unknown experiment": (
        ["pareto", "--experiment", "nope", "--tracking-uri", "{uri}"],
        "available: ['Default', 'grid', 'pg']",
    ),
    "report unknown experiment": (
        ["report", "--experiment", "nope", "--tracking-uri", "{uri}", "--out", "rep"],
        "--experiment 'nope' is not in",
    ),
    "pareto missing db": (["pareto", "--experiment", "grid"], "no such database file"),
    "report ui-url not a url": (
        [
            *("report", "--experiment", "grid", "--tracking-uri", "{uri}", "--out", "rep"),
            "--ui-url",
            "notaurl",
        ],
        "argument --ui-url: 'notaurl' is not an http(s) URL with a host",
    ),
    "report missing db": (
        ["report", "--experiment", "grid", "--out", "rep"],
        "no such database file",
    ),
    "dashboard missing db": (["dashboard", "known"], "no such database file"),
    "report missing study db": ([*R, "--storage", "sqlite:///{cwd}/o.db"], "no such database"),
    "pareto unknown objective": ([*P, "--objectives", "mean_speed"], "--objectives: ['mean_"),
    "pareto unknown maximize": ([*P, "--maximize", "fast"], "--maximize: ['fast']"),
    "pareto bad format": ([*P, "--format", "xls"], "argument --format: invalid choice"),
    "pareto bogus uri": (
        ["pareto", "--experiment", "grid", "--tracking-uri", "bogus://x"],
        "unknown scheme 'bogus'",
    ),
    "report bogus uri": (
        ["report", "--experiment", "grid", "--tracking-uri", "bogus://x", "--out", "rep"],
        "unknown scheme 'bogus'",
    ),
    "pareto dead server": (
        ["pareto", "--experiment", "grid", "--tracking-uri", "http://127.0.0.1:9"],
        "127.0.0.1:9 cannot be reached",
    ),
    "report dead server": (
        ["report", "--experiment", "g", "--tracking-uri", "http://127.0.0.1:9", "--out", "rep"],
        "127.0.0.1:9 cannot be reached",
    ),
    "pareto bad filter": ([*P, "--filter", "tags.x =="], "--filter: MLflow rejects"),
    "pareto filter matches nothing": ([*P, "--filter", "tags.`lander.trial` = '9'"], "match"),
    "pareto out is a folder": ([*P, "--out", "."], "argument --out: . is a folder"),
    "dashboard unknown study": (
        ["dashboard", "nope", "--storage", "{storage}"],
        "studies there: known",
    ),
    "dashboard port 0": (["dashboard", "known", "--storage", "{storage}", "--port", "0"], "--port"),
    "dashboard port too big": (
        ["dashboard", "known", "--storage", "{storage}", "--port", "70000"],
        "allowed: 1-65535",
    ),
    "dashboard port in use": (
        ["dashboard", "known", "--storage", "{storage}", "--port", "{busy}"],
        "is in use",
    ),
    "report out an existing file": (
        ["report", "--experiment", "grid", "--tracking-uri", "{uri}", "--out", "{file}"],
        "exists and is not a folder",
    ),
    "report masked storage, no password": (
        ["report", "--experiment", "pg", "--tracking-uri", "{uri}", "--out", "rep"],
        "needs a password",
    ),
    "report masked storage, dead server": (
        [
            "report",
            "--experiment",
            "pg",
            "--tracking-uri",
            "{uri}",
            "--out",
            "rep",
            "--storage",
            "postgresql://u:pw@127.0.0.1:9/db",
        ],
        "127.0.0.1:9 cannot be reached",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input(case, stores, busy_port, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("LANDER_STORAGE_PASSWORD", raising=False)
    argv, fragment = CASES[case]
    argv = [a.format(**stores, busy=busy_port, cwd=tmp_path) for a in argv]
    before = tree_state(tmp_path)
    shared = tree_state(stores["root"])
    t0 = time.monotonic()
    outcome = run_main(argv, capsys)
    assert time.monotonic() - t0 < 15, "a bad input must fail within seconds"
    assert outcome.code == 2, outcome.err
    assert len(outcome.error_lines) == 1, outcome.err
    assert fragment in outcome.error_lines[0]
    assert "Traceback" not in outcome.err
    assert tree_state(tmp_path) == before
    assert tree_state(stores["root"]) == shared
