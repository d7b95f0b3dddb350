"""The study engine end to end: real local Ray, real Optuna storage, real MLflow store."""

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import optuna
import pandas as pd
import pytest
import ray
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from studies.cli import main
from studies.engine import StudyDriver, SweepOptions, open_storage, run_sweep
from studies.errors import StudyError
from studies.spec import parse_spec

TINY = {
    "name": "tiny-tpe",
    "kind": "tpe",
    "seeds": 2,
    "episodes": 3,
    "test_episodes": 2,
    "loss": "area",
    "n_trials": 3,
    "agent": {
        "preset": "untuned",
        "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
    },
    "search_space": {
        "lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
        "hidden_2": {"type": "int", "low": 4, "high": 12, "step": 4},
    },
    "sampler": {"seed": 1, "n_startup_trials": 2},
    "bootstrap": {"n_resamples": 500},
    "parallel": {"trials_in_flight": 2, "seeds_per_task": 1},
}


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


def _children(client, experiment_id, parent):
    return client.search_runs([experiment_id], f"tags.mlflow.parentRunId = '{parent}'")


def test_tpe_sweep_end_to_end(tmp_path):
    spec = parse_spec(TINY)
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 3 and summary.best_value is not None
    study = optuna.load_study(study_name="tiny-tpe", storage=open_storage(summary.storage))
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(trials) == 3
    assert study.user_attrs["seeds"] == [0, 1]
    client = MlflowClient(summary.tracking_uri)
    parents = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'trial'")
    assert len(parents) == 3 and all(r.info.status == "FINISHED" for r in parents)
    for t in trials:
        assert set(t.user_attrs["seed_losses"]) == {"0", "1"}
        assert t.user_attrs["loss_ci_low"] <= t.user_attrs["loss_mean"] <= t.value
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.data.metrics["loss"] == pytest.approx(t.value)
        children = _children(client, summary.experiment_id, parent.info.run_id)
        assert sorted(c.data.tags["lander.seed"] for c in children) == ["0", "1"]
        for child in children:
            history = client.get_metric_history(child.info.run_id, "episode_return")
            assert [m.step for m in history] == [1, 2, 3]
            assert "test_mean_fuel_kg" in child.data.metrics
            names = {a.path for a in client.list_artifacts(child.info.run_id)}
            assert {"episodes.parquet", "qnetwork.pt"} <= names
    # The same command again finds the study done and adds nothing.
    again = run_sweep(spec, SweepOptions(root=tmp_path))
    assert again.finished == 3
    assert len(client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'trial'")) == 3
    # Export.
    out = tmp_path / "trials.csv"
    assert (
        main(
            [
                "export",
                "tiny-tpe",
                "--storage",
                summary.storage,
                "--format",
                "csv",
                "--out",
                str(out),
                "--plot",
                str(tmp_path / "parallel"),
            ]
        )
        == 0
    )
    table = pd.read_csv(out)
    assert len(table) == 3 and {"value", "params_lr", "user_attrs_loss_mean"} <= set(table.columns)
    assert (tmp_path / "parallel.png").stat().st_size > 1000
    assert "plotly" in (tmp_path / "parallel.html").read_text()[:200000].lower()


def test_grid_study(tmp_path):
    spec = parse_spec(
        {
            **TINY,
            "name": "tiny-grid",
            "kind": "grid",
            "n_trials": None,
            "search_space": {},
            "test_episodes": 0,
            "grid": {"env.tmax_xy_n": [5000.0, 9000.0], "gamma": [0.9]},
        }
    )
    summary = run_sweep(spec, SweepOptions(root=tmp_path, storage=f"journal:{tmp_path}/j.log"))
    study = optuna.load_study(study_name="tiny-grid", storage=open_storage(summary.storage))
    values = sorted(
        t.params["env.tmax_xy_n"] for t in study.get_trials(states=(TrialState.COMPLETE,))
    )
    assert values == [5000.0, 9000.0]


def test_bad_storage_and_changed_spec(tmp_path):
    with pytest.raises(StudyError, match="cannot be opened"):
        open_storage("nosuchdb://x/y")
    spec = parse_spec({**TINY, "name": "fixed", "n_trials": 1})
    run_sweep(spec, SweepOptions(root=tmp_path))
    changed = parse_spec({**TINY, "name": "fixed", "n_trials": 1, "episodes": 4})
    with pytest.raises(StudyError, match="episodes"):
        StudyDriver(changed, SweepOptions(root=tmp_path))
    study = optuna.load_study(
        study_name="fixed", storage=open_storage(f"sqlite:///{tmp_path}/optuna.db")
    )
    assert len(study.trials) == 1  # untouched


def test_cli_errors_are_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nkind = "tpe"\nepisodes = 3\n')
    assert main(["sweep", str(bad), "--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("lander sweep: error:") and "bad.toml" in err[-1]


def test_unreachable_ray_address(tmp_path):
    spec = tmp_path / "s.toml"
    spec.write_text(
        textwrap.dedent("""
        name = "unreachable"
        kind = "tpe"
        episodes = 3
        n_trials = 1
        [search_space]
        lr = { type = "float", low = 1e-4, high = 1e-3 }
    """)
    )
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "studies.cli",
            "sweep",
            str(spec),
            "--root",
            str(tmp_path),
            "--ray-address",
            "127.0.0.1:9",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2
    assert "cannot reach Ray" in proc.stderr.strip().splitlines()[-1]
    assert not (tmp_path / "optuna.db").exists() or "unreachable" not in {
        s.study_name for s in optuna.get_all_study_summaries(f"sqlite:///{tmp_path}/optuna.db")
    }


def _count(storage, name):
    study = optuna.load_study(study_name=name, storage=open_storage(storage))
    return study.get_trials(deepcopy=False)


def test_kill_and_resume_loses_and_duplicates_nothing(tmp_path):
    spec_path = tmp_path / "kill.toml"
    spec_path.write_text(
        textwrap.dedent("""
        name = "killme"
        kind = "tpe"
        seeds = 2
        episodes = 12
        loss = "area"
        n_trials = 5
        [agent]
        preset = "untuned"
        overrides = { hidden = [8, 8], batch_size = 8, replay_capacity = 500 }
        [search_space]
        lr = { type = "float", low = 1e-4, high = 1e-2, log = true }
        [bootstrap]
        n_resamples = 500
        [parallel]
        trials_in_flight = 2
        seeds_per_task = 2
    """)
    )
    storage = f"sqlite:///{tmp_path}/optuna.db"
    log = (tmp_path / "driver.log").open("w")
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local Ray
    proc = subprocess.Popen(
        [sys.executable, "-m", "studies.cli", "sweep", str(spec_path), "--root", str(tmp_path)],
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
        env=env,
    )
    deadline = time.time() + 420
    watcher = None  # one storage object, polled gently, so the driver is never starved
    try:
        while time.time() < deadline:
            time.sleep(2.0)
            if not (tmp_path / "optuna.db").exists():
                continue
            try:
                watcher = watcher or open_storage(storage)
                study = optuna.load_study(study_name="killme", storage=watcher)
                trials = study.get_trials(deepcopy=False)
            except Exception:
                continue
            states = [t.state for t in trials]
            if states.count(TrialState.COMPLETE) >= 1 and TrialState.RUNNING in states:
                break
            if proc.poll() is not None:
                break
        else:
            pytest.fail("the sweep never had a finished and a running trial")
        if proc.poll() is not None:
            tail = (tmp_path / "driver.log").read_text()[-3000:]
            pytest.fail(f"the driver exited ({proc.returncode}) before it could be killed:\n{tail}")
    finally:
        os.killpg(proc.pid, signal.SIGKILL)  # the driver and the Ray it started
        proc.wait()
    before = _count(storage, "killme")
    complete_before = {t.number for t in before if t.state == TrialState.COMPLETE}
    running_before = [t for t in before if t.state == TrialState.RUNNING]
    assert running_before
    summary = run_sweep(
        parse_spec(__import__("tomllib").loads(spec_path.read_text())), SweepOptions(root=tmp_path)
    )
    after = _count(storage, "killme")
    complete = [t for t in after if t.state == TrialState.COMPLETE]
    interrupted = [t for t in after if t.user_attrs.get("interrupted")]
    assert summary.finished == 5 and len(complete) == 5
    assert complete_before <= {t.number for t in complete}
    assert len(interrupted) == len(running_before)
    retried = {t.user_attrs.get("retry_of") for t in after} - {None}
    assert retried == {t.number for t in running_before}
    client = MlflowClient(summary.tracking_uri)
    parents = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'trial'")
    finished = [p for p in parents if p.info.status == "FINISHED"]
    assert len(finished) == 5  # one finished parent run per counted trial
    assert {p.info.run_id for p in finished} == {t.user_attrs["mlflow_run_id"] for t in complete}
    for p in finished:
        kids = [
            c
            for c in _children(client, summary.experiment_id, p.info.run_id)
            if c.info.status == "FINISHED"
        ]
        assert len(kids) == 2
    for p in parents:
        if p.info.status != "FINISHED":
            assert p.data.tags.get("lander.interrupted") == "true"
    assert Path(tmp_path / "optuna.db").exists()


def test_a_diverged_seed_fails_its_trial_with_the_reason(tmp_path):
    from studies.worker import SeedTaskResult

    spec = parse_spec({**TINY, "name": "diverging", "n_trials": 2})
    driver = StudyDriver(spec, SweepOptions(root=tmp_path))
    job = driver._launch()
    ray.get(job.refs)  # let the real tasks finish, then report one seed as diverged
    job.results = [SeedTaskResult(seed_losses={0: -10.0}, diverged={1: 2})]
    assert driver._complete(job) is None
    trial = driver.study.get_trials(deepcopy=False)[job.trial.number]
    assert trial.state == TrialState.FAIL
    assert trial.user_attrs["fail_reason"] == "diverged: seed 1 at episode 2"
    run = driver.client.get_run(job.run_id)
    assert run.info.status == "FAILED"
    assert run.data.tags["lander.fail_reason"].startswith("diverged")
    # The study goes on: a failed trial counts as finished, the next one runs.
    summary = driver.run()
    assert summary.finished == 2


def test_missing_demonstration_file_is_reported_before_work(tmp_path):
    spec = parse_spec({**TINY, "name": "nodemos", "demos": str(tmp_path / "none.npz")})
    with pytest.raises(StudyError, match=r"none\.npz"):
        StudyDriver(spec, SweepOptions(root=tmp_path))
    assert not (tmp_path / "optuna.db").exists()


def test_lander_ui_serves_the_store_on_loopback(tmp_path):
    import socket
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    proc = subprocess.Popen(
        [sys.executable, "-m", "studies.cli", "ui", "--tracking-uri", uri, "--port", str(port)],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    try:
        first = proc.stdout.readline()
        assert f"http://127.0.0.1:{port}" in first
        for _ in range(90):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=2) as r:
                    assert r.status == 200
                    break
            except OSError:
                time.sleep(1)
        else:
            pytest.fail("the MLflow UI did not come up")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)


def test_appendix_a_spec_runs_on_a_tiny_budget(tmp_path):
    import tomllib

    from studies.sweep_cmd import bundled_spec

    data = tomllib.loads(bundled_spec("appendix-a.toml").read_text())
    data.update(
        seeds=2,
        episodes=3,
        test_episodes=2,
        name="appendix-a-tiny",
        agent={
            "preset": "raw-reward",
            "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
        },
        bootstrap={"n_resamples": 500},
    )
    data["parallel"]["seeds_per_task"] = 2
    summary = run_sweep(parse_spec(data), SweepOptions(root=tmp_path))
    assert summary.finished == 1 and summary.best_value is not None
    client = MlflowClient(summary.tracking_uri)
    seeds = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'seed'")
    assert len(seeds) == 2 and all("test_mean_xy_position_m" in r.data.metrics for r in seeds)


def test_a_one_trial_ppo_sweep(tmp_path):
    spec = parse_spec(
        {
            "name": "ppo-one",
            "kind": "tpe",
            "seeds": 2,
            "episodes": 2,
            "test_episodes": 2,
            "loss": "area",
            "n_trials": 1,
            "agent": {"preset": "ppo-default"},
            "search_space_fn": "sample_ppo_params",
            "bootstrap": {"n_resamples": 500},
            "parallel": {"trials_in_flight": 1, "seeds_per_task": 2},
        }
    )
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 1 and summary.best_value is not None
    assert {"learning_rate", "n_steps", "one_minus_gamma"} <= set(summary.best_params)
    client = MlflowClient(summary.tracking_uri)
    seeds = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'seed'")
    assert len(seeds) == 2
    history = client.get_metric_history(seeds[0].info.run_id, "episode_return")
    assert [m.step for m in history] == [1, 2]


def test_a_one_trial_sb3_dqn_grid(tmp_path):
    spec = parse_spec(
        {
            "name": "sb3-dqn-one",
            "kind": "grid",
            "seeds": 2,
            "episodes": 2,
            "test_episodes": 2,
            "loss": "area",
            "agent": {"preset": "sb3-dqn", "overrides": {"hidden": [16, 16], "batch_size": 16}},
            "grid": {"lr": [1e-4]},
            "bootstrap": {"n_resamples": 500},
            "parallel": {"trials_in_flight": 1, "seeds_per_task": 2},
        }
    )
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 1 and summary.best_params == {"lr": 1e-4}
    client = MlflowClient(summary.tracking_uri)
    seeds = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'seed'")
    assert len(seeds) == 2 and all("test_mean_fuel_kg" in r.data.metrics for r in seeds)


def test_lander_dashboard_serves_the_study_on_loopback(tmp_path):
    import socket
    import urllib.request

    spec = parse_spec({**TINY, "name": "dash", "n_trials": 1, "test_episodes": 0})
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "studies.cli",
            "dashboard",
            "dash",
            "--storage",
            summary.storage,
            "--port",
            str(port),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
        start_new_session=True,
    )
    try:
        assert f"http://127.0.0.1:{port}" in proc.stdout.readline()
        for _ in range(60):
            try:
                with urllib.request.urlopen(f"http://127.0.0.1:{port}/api/studies", timeout=2) as r:
                    assert "dash" in r.read().decode()
                    break
            except OSError:
                time.sleep(1)
        else:
            pytest.fail("optuna-dashboard did not come up")
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
