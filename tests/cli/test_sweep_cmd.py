"""``lander sweep`` (TPE and eqlm-grid), ``export`` and ``ui`` as a user types them.

The grid's two README commands run through the installed ``lander`` script (the first as
a subprocess, the second in-process on the module's Ray) on a 2 x 2 x 1 stand-in spec.
"""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.request
from pathlib import Path

import optuna
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from studies.stores import default_storage, default_tracking_uri
from tests.cli.helpers import run_main

SPECS = Path(__file__).parent / "specs"
GRID = SPECS / "b-grid-tiny.toml"
TPE = SPECS / "b-tpe-tiny.toml"
LANDER = Path(sys.executable).parent / "lander"


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("RAY_ADDRESS", None)
    return env


def _cells(client: MlflowClient, eid: str) -> list[tuple[int, int, int]]:
    runs = client.search_runs([eid], "tags.`lander.kind` = 'cell'", max_results=1000)
    return sorted(
        (
            int(r.data.tags["lander.pretrain"]),
            int(r.data.tags["lander.init"]),
            int(r.data.tags["lander.seed"]),
        )
        for r in runs
        if r.info.status == "FINISHED"
    )


def test_readme_grid_commands_run_and_refine(
    tmp_path: Path, request: pytest.FixtureRequest, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "r"
    # `lander sweep SPEC --root ROOT`, in-process (tests/cli/test_readme.py runs the README's
    # grid commands through the installed script).
    request.getfixturevalue("local_ray")
    done = run_main(["sweep", str(GRID), "--root", str(root)], capsys)
    assert done.code == 0, done.err[-2000:]
    # Progress: pretraining episodes (2 runs x 2 episodes), then the 4 cells.
    assert re.search(r"pretraining: 100%\|.*\| 4/4 \[", done.err), done.err[-2000:]
    assert re.search(r"cells: 100%\|.*\| 4/4 \[", done.err), done.err[-2000:]
    client = MlflowClient(default_tracking_uri(root))
    exp = client.get_experiment_by_name("b-grid-tiny")
    assert exp is not None
    eid = exp.experiment_id
    assert _cells(client, eid) == [(0, 0, 0), (0, 1, 0), (1, 0, 0), (1, 1, 0)]
    pretrain = client.search_runs([eid], "tags.`lander.kind` = 'pretrain'")
    assert sorted(r.data.tags["lander.pretrain"] for r in pretrain) == ["0", "1"]
    out = done.out
    assert "grid 'b-grid-tiny': 4 cells finished (4 run now), 2 pretraining runs" in out
    assert f"lander pareto --experiment b-grid-tiny --root {root}" in out
    report = f"lander report --experiment b-grid-tiny --root {root} --out {root}/b-grid-tiny-report"
    assert report in out
    assert f"lander ui --root {root}" in out

    # `lander sweep SPEC --refine 1,1 --extra-seeds 2 --root ROOT`.
    refined = run_main(
        ["sweep", str(GRID), "--refine", "1,1", "--extra-seeds", "2", "--root", str(root)], capsys
    )
    assert refined.code == 0, refined.err
    assert "6 cells finished (2 run now)" in refined.out
    cells = _cells(client, eid)
    assert [c for c in cells if c[:2] == (1, 1)] == [(1, 1, 0), (1, 1, 1), (1, 1, 2)]
    assert len(cells) == 6
    assert len(client.search_runs([eid], "tags.`lander.kind` = 'pretrain'")) == 2


def test_tpe_sweep_closing_lines_and_export(
    tmp_path: Path, local_ray: None, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "r"
    swept = run_main(["sweep", str(TPE), "--root", str(root)], capsys)
    assert swept.code == 0, swept.err
    out = swept.out
    assert "study 'b-tpe-tiny': 2 trials finished" in out
    assert f"Optuna storage: {default_storage(root)}" in out
    assert f"lander ui --root {root}" in out
    assert f"lander export b-tpe-tiny --root {root}" in out
    report = f"lander report --experiment b-tpe-tiny --root {root} --out {root}/b-tpe-tiny-report"
    assert report in out
    assert f"lander dashboard b-tpe-tiny --root {root}" in out
    # Every run, the driver's trial runs and the workers' seed runs, carries MLflow's
    # context tags: who ran which command from which commit.
    import getpass

    repo = Path(__file__).resolve().parents[2]
    head = subprocess.run(
        ["git", "rev-parse", "HEAD"], cwd=repo, capture_output=True, text=True, check=True
    ).stdout.strip()
    client = MlflowClient(default_tracking_uri(root))
    experiment = client.get_experiment_by_name("b-tpe-tiny")
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id], max_results=1000)
    kinds = {r.data.tags["lander.kind"] for r in runs}
    assert {"trial", "seed"} <= kinds
    for run in runs:
        tags = run.data.tags
        assert tags["mlflow.user"] == getpass.getuser()
        assert tags["mlflow.source.name"] == f"lander sweep {TPE} --root {root}"
        assert tags["mlflow.source.type"] == "LOCAL"
        assert tags["mlflow.source.git.commit"] == head

    # One failed trial besides the two complete ones.
    study = optuna.load_study(study_name="b-tpe-tiny", storage=default_storage(root))
    study.tell(study.ask(), state=optuna.trial.TrialState.FAIL)
    complete = {t.number: t for t in study.trials if t.state.name == "COMPLETE"}
    assert len(complete) == 2

    csv = tmp_path / "t.csv"
    exported = run_main(["export", "b-tpe-tiny", "--root", str(root), "--out", str(csv)], capsys)
    assert exported.code == 0, exported.err
    assert exported.out.strip() == f"wrote {csv} (csv, 2 complete trials)"
    frame = pd.read_csv(csv)
    assert list(frame.columns[:6]) == [
        "trial", "state", "loss", "loss_mean", "loss_ci_low", "loss_ci_high",
    ]  # fmt: skip
    assert {"lr", "gamma", "duration_s", "mlflow_run_id"} <= set(frame.columns)
    assert not [c for c in frame.columns if c.startswith(("params_", "user_attrs_"))]
    assert set(frame["state"]) == {"COMPLETE"}
    for _, row in frame.iterrows():
        t = complete[int(row["trial"])]
        assert row["loss"] == pytest.approx(t.value)
        assert row["lr"] == pytest.approx(t.params["lr"])
        assert row["loss_ci_high"] == pytest.approx(t.user_attrs["loss_ci_high"])

    everything = run_main(
        ["export", "b-tpe-tiny", "--root", str(root), "--all", "--format", "csv"], capsys
    )
    assert everything.code == 0, everything.err
    states = pd.read_csv(__import__("io").StringIO(everything.out))["state"]
    assert sorted(states) == ["COMPLETE", "COMPLETE", "FAIL"]

    page = tmp_path / "t.html"
    stem = tmp_path / "plots" / "par"
    shown = run_main(
        ["export", "b-tpe-tiny", "--root", str(root), "--out", str(page), "--plot", str(stem)],
        capsys,
    )
    assert shown.code == 0, shown.err
    text = page.read_text()
    assert text.startswith("<!doctype html>") and "<th>loss_ci_high</th>" in text
    assert text.count("<td>COMPLETE</td>") == 2
    assert f"wrote {page} (html, 2 complete trials)" in shown.out
    assert stem.with_suffix(".png").stat().st_size > 5000
    assert "plotly" in stem.with_suffix(".html").read_text()

    md = run_main(["export", "b-tpe-tiny", "--root", str(root)], capsys)
    assert md.code == 0 and md.out.lstrip().startswith("|   trial | state")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _descendants(pid: int) -> set[int]:
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                stat = Path(f"/proc/{entry}/stat").read_text()
            except OSError:
                continue
            parents[int(entry)] = int(stat.rsplit(")", 1)[1].split()[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {p for p, pp in parents.items() if pp in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_ui_serves_and_sigterm_stops_the_server_and_its_workers(tmp_path: Path) -> None:
    """The README's `lander ui`, as typed but for a free port (5000 may be taken), in a
    folder whose default store (runs/mlflow.db) holds an experiment."""
    from studies.stores import open_tracking

    (tmp_path / "runs").mkdir()
    open_tracking(default_tracking_uri(tmp_path / "runs")).create_experiment("b-ui")
    port = _free_port()
    proc = subprocess.Popen(
        [str(LANDER), "ui", "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        env=_env(),
        cwd=tmp_path,
    )
    children: set[int] = set()
    try:
        assert proc.stdout is not None
        first = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}/#/experiments?workflowType=machine_learning" in first
        # lander says when the server answers; it must answer then.
        ready = f"ready: http://127.0.0.1:{port}/#/experiments?workflowType=machine_learning"
        seen: list[str] = []
        reader = threading.Thread(
            target=lambda: seen.extend(iter(proc.stdout.readline, "")), daemon=True
        )
        reader.start()
        deadline = time.monotonic() + 300  # a loaded machine starts 2 workers slowly
        while time.monotonic() < deadline and not any(s.startswith(ready) for s in seen):
            assert proc.poll() is None, seen
            time.sleep(0.2)
        assert any(s.startswith(ready) for s in seen), seen
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=5) as r:
            assert r.status == 200
        children = _descendants(proc.pid)
        assert children  # the server (and its workers) run as children of lander
        proc.send_signal(signal.SIGTERM)
        code = proc.wait(timeout=30)
        time.sleep(0.5)
        assert not [p for p in children if _alive(p)]  # no server or worker outlives lander
        assert code == 0
    finally:
        for pid in [proc.pid, *children]:  # clean up whatever a failure left running
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
    with socket.socket() as s, pytest.raises(OSError):
        s.settimeout(2)
        s.connect(("127.0.0.1", port))
