"""``lander sweep`` refuses and finishes without Ray, and stops cleanly on SIGTERM.

No ``local_ray`` fixture in this module on purpose: the in-process tests check that the
command never initialised Ray in this process (the SIGTERM test starts Ray as a user's
sweep does, and shuts it down).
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
import tomllib
from pathlib import Path

import optuna
import ray
from mlflow.tracking import MlflowClient
from optuna.distributions import BaseDistribution, CategoricalDistribution, FloatDistribution
from optuna.trial import TrialState, create_trial

from studies.engine import StudyDriver, SweepOptions, open_storage
from studies.spec import parse_spec
from tests.cli.helpers import run_main, tree_state

SPECS = Path(__file__).parent / "specs"
TPE = SPECS / "b-tpe-tiny.toml"
LANDER = Path(sys.executable).parent / "lander"


def _stderr_lines(err: str) -> list[str]:
    """stderr as a terminal shows it: tqdm redraws its bar with carriage returns."""
    return [line for line in re.split(r"[\r\n]", err) if line.strip()]


def _study(root: Path, name: str) -> optuna.Study:
    return optuna.load_study(
        study_name=name, storage=open_storage(f"sqlite:///{(root / 'optuna.db').resolve()}")
    )


def _create(root: Path, spec_path: Path) -> optuna.Study:
    """The study of ``spec_path`` as a first sweep creates it (no trial run yet)."""
    StudyDriver(parse_spec(tomllib.loads(spec_path.read_text())), SweepOptions(root=root))
    return _study(root, tomllib.loads(spec_path.read_text())["name"])


def test_a_changed_spec_is_refused_before_ray_starts(tmp_path, capsys):
    _create(tmp_path, TPE)
    changed = tmp_path / "changed.toml"
    changed.write_text(TPE.read_text().replace("episodes = 3", "episodes = 4"))
    before = tree_state(tmp_path)
    outcome = run_main(["sweep", str(changed), "--root", str(tmp_path)], capsys)
    assert outcome.code == 2
    assert len(outcome.error_lines) == 1
    assert "other settings (episodes)" in outcome.error_lines[0]
    assert _stderr_lines(outcome.err) == outcome.error_lines  # no progress bar before it
    assert not ray.is_initialized()
    assert tree_state(tmp_path) == before


def test_a_study_held_by_a_live_driver_is_refused_before_ray_starts(tmp_path, capsys):
    study = _create(tmp_path, TPE)
    # A lease as a live driver on this host writes it: this test process is that driver.
    import psutil

    me = os.getpid()
    lease = {
        "host": socket.gethostname(),
        "pid": me,
        "started": psutil.Process(me).create_time(),
        "seen": time.time(),
        "token": "other",
    }
    study.set_user_attr("lander_lease", lease)
    outcome = run_main(["sweep", str(TPE), "--root", str(tmp_path)], capsys)
    assert outcome.code == 2 and len(outcome.error_lines) == 1
    assert "is being run by another driver" in outcome.error_lines[0]
    assert not ray.is_initialized()
    assert _study(tmp_path, "b-tpe-tiny").trials == []


def test_a_finished_study_says_nothing_to_run_without_ray(tmp_path, capsys):
    study = _create(tmp_path, TPE)
    dists: dict[str, BaseDistribution] = {
        "lr": FloatDistribution(1e-4, 3e-3, log=True),
        "gamma": FloatDistribution(0.9, 0.99),
    }
    for lr, value in ((1e-3, 5.0), (2e-3, 4.0)):
        study.add_trial(
            create_trial(params={"lr": lr, "gamma": 0.95}, distributions=dists, value=value)
        )
    before = tree_state(tmp_path)
    outcome = run_main(["sweep", str(TPE), "--root", str(tmp_path)], capsys)
    assert outcome.code == 0, outcome.err
    assert outcome.out.strip().splitlines() == [
        "study 'b-tpe-tiny': already has 2 of 2 trials; nothing to run "
        "(raise --n-trials to run more)"
    ]
    assert _stderr_lines(outcome.err) == []  # no progress bar
    assert not ray.is_initialized()
    assert tree_state(tmp_path) == before


def test_a_grid_whose_points_all_ran_says_so_and_how_many_failed(tmp_path, capsys):
    spec = tmp_path / "g.toml"
    spec.write_text(
        'name = "g"\nkind = "grid"\nseeds = 1\nepisodes = 2\n[grid]\nlr = [1e-3, 2e-3]\n'
    )
    study = _create(tmp_path, spec)
    dists: dict[str, BaseDistribution] = {"lr": CategoricalDistribution([1e-3, 2e-3])}
    for lr, state in ((1e-3, TrialState.FAIL), (2e-3, TrialState.COMPLETE)):
        study.add_trial(
            create_trial(
                params={"lr": lr},
                distributions=dists,
                state=state,
                value=None if state == TrialState.FAIL else 1.0,
            )
        )
    # --n-trials cannot add points to a grid
    outcome = run_main(["sweep", str(spec), "--root", str(tmp_path), "--n-trials", "5"], capsys)
    assert outcome.code == 0, outcome.err
    assert outcome.out.strip().splitlines() == [
        "study 'g': all 2 points of the grid have been run, 1 of them failed (see `lander ui`); "
        "nothing to run (a grid runs each point once: name the spec anew to run it again)"
    ]
    assert not ray.is_initialized()


SLOW = """
name = "sigterm"
kind = "tpe"
seeds = 2
episodes = 20
test_episodes = 0
loss = "area"
n_trials = 1

[agent]
preset = "untuned"
overrides = { hidden = [8, 8], batch_size = 8, replay_capacity = 500 }

[search_space]
lr = { type = "float", low = 1e-4, high = 1e-2, log = true }

[bootstrap]
n_resamples = 200

[parallel]
trials_in_flight = 1
seeds_per_task = 2
threads_per_task = 1
"""


def test_sigterm_marks_the_running_trial_interrupted_and_a_rerun_resumes(
    tmp_path, capsys, monkeypatch
):
    """In this process, so that it costs no Ray of its own twice over; the subprocess test
    below sends a signal to a real ``lander`` process."""
    spec = tmp_path / "sigterm.toml"
    spec.write_text(SLOW)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)  # a local Ray, as a user gets
    argv = ["sweep", str(spec), "--root", str(tmp_path)]
    stray: list[int] = []  # a SIGTERM that came after the engine had let go of it
    previous = signal.signal(signal.SIGTERM, lambda *_: stray.append(1))
    running: list[int] = []

    def terminate_once_training() -> None:
        deadline = time.time() + 300
        watcher = None  # one storage object, polled gently, so the driver is never starved
        while time.time() < deadline and not running:
            time.sleep(0.5)
            try:
                watcher = watcher or open_storage(f"sqlite:///{tmp_path}/optuna.db")
                trials = optuna.load_study(study_name="sigterm", storage=watcher).trials
            except Exception:
                continue
            running.extend(t.number for t in trials if t.state == TrialState.RUNNING)
        if running:
            time.sleep(2.0)  # the trial's Ray task is training now
            os.kill(os.getpid(), signal.SIGTERM)

    watcher = threading.Thread(target=terminate_once_training, daemon=True)
    watcher.start()
    try:
        outcome = run_main(argv, capsys)
        watcher.join(timeout=60)
        assert running, "the sweep never had a running trial"
        assert stray == [], "the trial ended before the SIGTERM came"
        assert outcome.code == 143, outcome.err[-3000:]  # 128 + SIGTERM, as a shell says
        assert not ray.is_initialized()  # the Ray it started is shut down
        err = outcome.err
        assert "SIGTERM received" not in err and "Traceback" not in err
        assert "resuming" not in err  # a new study
        assert err.strip().splitlines()[-1] == (
            "lander sweep: interrupted; 1 running trials marked interrupted and re-queued; "
            "run the same command to resume"
        )
        study = _study(tmp_path, "sigterm")
        killed = study.trials[running[0]]
        assert killed.state == TrialState.FAIL and killed.user_attrs.get("interrupted") is True
        assert study.user_attrs.get("lander_lease") is None  # released
        assert [t.state for t in study.trials[1:]] == [TrialState.WAITING]  # re-queued
        client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
        parent = client.get_run(killed.user_attrs["mlflow_run_id"])
        assert parent.info.status == "KILLED"
        assert parent.data.tags.get("lander.interrupted") == "true"
        # The same command again finishes the study: one counted trial, the retried one.
        again = run_main(argv, capsys)
        assert again.code == 0, again.err[-3000:]
        # it says that it resumes, and from where (the interrupted trial does not count)
        assert again.err.startswith("study 'sigterm': resuming with 0 of "), again.err[:300]
    finally:
        signal.signal(signal.SIGTERM, previous)
        ray.shutdown()
    after = _study(tmp_path, "sigterm").trials
    complete = [t for t in after if t.state == TrialState.COMPLETE]
    assert len(complete) == 1 and complete[0].user_attrs.get("retry_of") == running[0]
    assert complete[0].params == killed.params


def test_an_interrupted_reproduction_says_that_its_work_is_kept_and_how_to_resume(tmp_path):
    out = tmp_path / "reproduce"
    stores = out / "stores" / "smoke"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local Ray
    command = [str(LANDER), "reproduce", "4.4", "--scale", "smoke", "--out", str(out)]
    proc = subprocess.Popen(
        command, stderr=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        running = False
        deadline = time.time() + 300
        while time.time() < deadline and proc.poll() is None and not running:
            time.sleep(0.2)
            try:
                study = _study(stores, "reproduce-4.4-smoke")
            except Exception:
                continue
            running = any(t.state == TrialState.RUNNING for t in study.trials)
        assert running, "the reproduction never had a running trial"
        proc.send_signal(signal.SIGINT)  # its seed tasks are still starting their workers
        _, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"lander reproduce: interrupted; what finished is kept in {stores}; "
        "run the same command to resume"
    )
    assert not (out / "table_4.4.md").exists()
