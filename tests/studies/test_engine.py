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

from cli.main import main
from lander import numerics
from studies.engine import StudyDriver, SweepOptions, open_storage, run_sweep
from studies.errors import StudyError
from studies.kind import Progress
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
    shown: list[Progress] = []
    summary = run_sweep(spec, SweepOptions(root=tmp_path), progress=shown.append)
    # The bar says how far the trials in flight have trained (2 seed tasks x 3 episodes
    # each: a first report is at most half of a trial), not only how many have ended.
    training = [p.details["training"] for p in shown if "training" in p.details]
    shares = {int(part.rstrip("%")) for text in training for part in text.split(",")}
    assert any(0 < share < 100 for share in shares), training
    assert summary.finished == 3 and summary.best_value is not None
    study = optuna.load_study(study_name="tiny-tpe", storage=open_storage(summary.storage))
    trials = study.get_trials(states=(TrialState.COMPLETE,))
    assert len(trials) == 3
    assert study.user_attrs["seeds"] == [0, 1]
    assert study.metric_names == ["loss_area_ci_high"]  # the dashboard's objective name
    assert study.user_attrs.get("lander_lease") is None  # released at the end
    client = MlflowClient(summary.tracking_uri)
    parents = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'trial'")
    assert len(parents) == 3 and all(r.info.status == "FINISHED" for r in parents)
    for t in trials:
        assert set(t.user_attrs["seed_losses"]) == {"0", "1"}
        assert t.user_attrs["loss_ci_low"] <= t.user_attrs["loss_mean"] <= t.value
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.data.metrics["loss"] == pytest.approx(t.value)
        assert [a.path for a in client.list_artifacts(parent.info.run_id)] == ["trial_summary.md"]
        text = Path(client.download_artifacts(parent.info.run_id, "trial_summary.md")).read_text()
        assert f"**{t.value:.6g}**" in text and f"| lr | {t.params['lr']} |" in text
        for seed, value in t.user_attrs["seed_losses"].items():
            assert f"| {seed} | {value:.6g} |" in text
        children = _children(client, summary.experiment_id, parent.info.run_id)
        assert sorted(c.data.tags["lander.seed"] for c in children) == ["0", "1"]
        for child in children:
            # The worker's own arithmetic, read in the worker: the level of this process,
            # whose variables a local Ray's workers inherit.
            here = numerics.in_force(load_torch=True)
            assert child.data.tags["lander.numerics"] == here.mode
            assert child.data.tags["lander.simd"] == here.simd()
            assert child.data.tags["lander.cpu"] == here.cpu
            history = client.get_metric_history(child.info.run_id, "episode_return")
            assert [m.step for m in history] == [1, 2, 3]
            td = client.get_metric_history(child.info.run_id, "episode_mean_td_loss")
            assert [m.step for m in td] == [1, 2, 3]
            assert all(m.value > 0 for m in td[1:])  # updates ran: a real mean squared error
            assert "test_mean_fuel_kg" in child.data.metrics
            # The trial's hyperparameters on every seed run, as on the parent.
            for key, value in parent.data.params.items():
                assert child.data.params[key] == value
            assert child.data.params["param.lr"] == str(t.params["lr"])
            assert child.data.params["seed"] == child.data.tags["lander.seed"]
            # Real durations: the run starts when training starts, before the metrics.
            first_metric = min(m.timestamp for m in history)
            assert child.info.start_time < first_metric - 50
            assert child.info.end_time >= first_metric
            names = {a.path for a in client.list_artifacts(child.info.run_id)}
            # A new experiment names the network by its seed; a stored one (scheme 1) keeps
            # "qnetwork.pt" (tests/studies/test_schemes.py).
            network = f"network_seed{child.data.tags['lander.seed']}.pt"
            expected = {"episodes.parquet", network, "test_table.md", "learning_curve.png"}
            assert expected <= names and "qnetwork.pt" not in names
            table = Path(client.download_artifacts(child.info.run_id, "test_table.md"))
            assert "Success rate" in table.read_text()
            assert table.read_text().count("\n| ") == 5  # header + 4 quantities
            png = Path(client.download_artifacts(child.info.run_id, "learning_curve.png"))
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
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
    assert len(table) == 3 and {"loss", "lr", "loss_mean"} <= set(table.columns)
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
            "cli.main",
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
    assert "--ray-address 127.0.0.1:9 cannot be reached" in proc.stderr.strip().splitlines()[-1]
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
        [sys.executable, "-m", "cli.main", "sweep", str(spec_path), "--root", str(tmp_path)],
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
            if proc.poll() is not None:
                break
            # Not before the driver's bar: the driver has made the storage's schema by then
            # (opening a fresh SQLite storage while it writes the schema races with it).
            if "sweep:" not in (tmp_path / "driver.log").read_text():
                continue
            try:
                watcher = watcher or open_storage(storage, create=False)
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
    # End to end: lr = 1e30 makes Q non-finite at the first update of every seed.
    spec = parse_spec(
        {
            **TINY,
            "name": "diverging",
            "kind": "grid",
            "n_trials": None,
            "search_space": {},
            "test_episodes": 0,
            "grid": {"lr": [1e30, 1e-3]},
        }
    )
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 2  # a failed trial counts as finished; the study goes on
    assert summary.failed == 1 and summary.pruned == 0
    study = optuna.load_study(study_name="diverging", storage=open_storage(summary.storage))
    by_lr = {t.params["lr"]: t for t in study.get_trials()}
    bad, good = by_lr[1e30], by_lr[1e-3]
    assert bad.state == TrialState.FAIL and good.state == TrialState.COMPLETE
    assert bad.user_attrs["fail_reason"] == "diverged: seed 0 at episode 1, seed 1 at episode 1"
    client = MlflowClient(summary.tracking_uri)
    run = client.get_run(bad.user_attrs["mlflow_run_id"])
    assert run.info.status == "FAILED"
    assert run.data.tags["lander.fail_reason"] == bad.user_attrs["fail_reason"]
    seeds = _children(client, summary.experiment_id, run.info.run_id)
    assert len(seeds) == 2
    assert all(
        c.info.status == "FAILED" and c.data.tags["lander.diverged"] == "true" for c in seeds
    )
    assert all(c.data.metrics["diverged_at_episode"] == 1 for c in seeds)
    assert summary.best_params == {"lr": 1e-3}


def test_a_sweep_whose_every_trial_failed_exits_1(tmp_path, capsys):
    from tests.cli.helpers import run_main

    spec = tmp_path / "fails.toml"
    spec.write_text(
        'name = "all-diverge"\nkind = "grid"\nseeds = 1\nepisodes = 2\ntest_episodes = 0\n'
        '[agent]\npreset = "untuned"\n'
        "overrides = { hidden = [8, 8], batch_size = 8, replay_capacity = 500 }\n"
        "[grid]\nlr = [1e30, 1e31]\n"
    )
    outcome = run_main(["sweep", str(spec), "--root", str(tmp_path)], capsys)
    assert outcome.code == 1, outcome.err
    assert "2 trials finished (2 of them failed)" in outcome.out
    assert outcome.err.strip().splitlines()[-1] == (
        "lander sweep: every trial of study 'all-diverge' failed"
    )


def test_missing_demonstration_file_is_reported_before_work(tmp_path):
    agent = {"preset": "untuned", "overrides": {**TINY["agent"]["overrides"], "k_demo": 2}}
    spec = parse_spec(
        {**TINY, "name": "nodemos", "agent": agent, "demos": str(tmp_path / "none.npz")}
    )
    with pytest.raises(StudyError, match=r"none\.npz"):
        StudyDriver(spec, SweepOptions(root=tmp_path))
    assert not (tmp_path / "optuna.db").exists()


@pytest.mark.slow  # the default run covers this twice: the README's `lander ui` and test_sweep_cmd
def test_lander_ui_serves_the_store_on_loopback(tmp_path):
    import socket
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    from studies.stores import open_tracking

    uri = f"sqlite:///{tmp_path}/mlflow.db"
    open_tracking(uri)  # `lander ui` only reads: the store must exist
    proc = subprocess.Popen(
        [sys.executable, "-m", "cli.main", "ui", "--tracking-uri", uri, "--port", str(port)],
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

    from studies.spec_files import bundled_spec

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


@pytest.mark.slow  # the default run serves it twice: README's `lander dashboard`, test_report_cmd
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
            "cli.main",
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


# ------------------------------------------------------------- resume and fingerprints

OLD_KEYS = ("kind", "seeds", "episodes", "loss", "agent", "env", "test_env")


def test_a_changed_spec_is_refused_naming_what_changed(tmp_path):
    spec = parse_spec({**TINY, "name": "fp"})
    StudyDriver(spec, SweepOptions(root=tmp_path))  # creates the study, runs nothing
    changes = {  # a table's own key is named where it changed
        "search_space.hidden_2": {**TINY, "search_space": {"lr": TINY["search_space"]["lr"]}},
        "bootstrap.n_resamples": {**TINY, "bootstrap": {"n_resamples": 600}},
        "loss_last_n": {**TINY, "loss_last_n": 7},
        # a resumed study would otherwise mix test tables of two sizes
        "test_episodes": {**TINY, "test_episodes": TINY.get("test_episodes", 0) + 3},
    }
    for key, data in changes.items():
        with pytest.raises(StudyError, match=rf"other settings \({key}\)"):
            StudyDriver(parse_spec({**data, "name": "fp"}), SweepOptions(root=tmp_path))


def test_a_study_stored_before_the_new_fingerprint_resumes_and_records_it(tmp_path):
    spec = parse_spec({**TINY, "name": "old", "n_trials": 1, "test_episodes": 0})
    storage = open_storage(f"sqlite:///{tmp_path}/optuna.db")
    study = optuna.create_study(study_name="old", storage=storage, direction="minimize")
    old = {k: v for k, v in spec.fingerprint().items() if k in OLD_KEYS}
    study.set_user_attr("lander_fingerprint", old)
    study.set_user_attr("seeds", spec.seed_list)
    assert study.metric_names is None
    # A changed old key is still refused, and the stored fingerprint stays as it was.
    with pytest.raises(StudyError, match=r"\(episodes\)"):
        StudyDriver(parse_spec({**TINY, "name": "old", "episodes": 4}), SweepOptions(root=tmp_path))
    assert study.user_attrs["lander_fingerprint"] == old
    # The same spec resumes (a new key is no reason to refuse) and records the new keys.
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 1
    assert study.user_attrs["lander_fingerprint"] == spec.fingerprint()
    assert study.metric_names == ["loss_area_ci_high"]
    # From now on a change of a new key is refused too.
    with pytest.raises(StudyError, match=r"\(loss_last_n\)"):
        StudyDriver(
            parse_spec(
                {**TINY, "name": "old", "n_trials": 1, "test_episodes": 0, "loss_last_n": 9}
            ),
            SweepOptions(root=tmp_path),
        )


def test_a_resumed_tpe_study_does_not_repeat_configurations(tmp_path):
    # All four trials are TPE start-up draws; a sampler seeded the same way in each new
    # driver would draw trial 0's parameters again for trial 2.
    data = {**TINY, "name": "norepeat", "test_episodes": 0}
    data["sampler"] = {"seed": 1, "n_startup_trials": 10}
    data["parallel"] = {"trials_in_flight": 1, "seeds_per_task": 2}
    spec = parse_spec(data)
    assert run_sweep(spec, SweepOptions(root=tmp_path, n_trials=2)).finished == 2
    summary = run_sweep(spec, SweepOptions(root=tmp_path, n_trials=4))  # a new driver
    assert summary.finished == 4
    study = optuna.load_study(study_name="norepeat", storage=open_storage(summary.storage))
    params = [tuple(sorted(t.params.items())) for t in study.get_trials()]
    assert len(params) == 4 and len(set(params)) == 4


def test_an_exhausted_grid_ends_instead_of_repeating(tmp_path):
    spec = parse_spec(
        {
            **TINY,
            "name": "one-point",
            "kind": "grid",
            "n_trials": None,
            "search_space": {},
            "test_episodes": 0,
            "grid": {"gamma": [0.9]},
            "parallel": {"trials_in_flight": 1, "seeds_per_task": 2},
        }
    )
    summary = run_sweep(spec, SweepOptions(root=tmp_path, n_trials=3))
    assert summary.finished == 1
    assert summary.stopped == "all 1 points of the grid have been run"
    study = optuna.load_study(study_name="one-point", storage=open_storage(summary.storage))
    assert [t.state for t in study.get_trials()] == [TrialState.COMPLETE]


def test_a_trial_finished_by_someone_else_is_skipped_not_a_crash(tmp_path, capfd):
    # A trial of this driver's that another writer failed meanwhile (what a second driver's
    # recovery did before leases): telling its result must log and go on.
    spec = parse_spec({**TINY, "name": "stolen", "n_trials": 1, "test_episodes": 0})
    driver = StudyDriver(spec, SweepOptions(root=tmp_path))
    job = driver._launch()
    assert job is not None
    other = optuna.load_study(
        study_name="stolen", storage=open_storage(f"sqlite:///{tmp_path}/optuna.db")
    )
    other.tell(job.trial.number, state=TrialState.FAIL)
    # the units stream their progress: the last item of each is its result
    job.results = [[ray.get(item) for item in ref][-1].value for ref in job.refs]
    assert driver._complete(job) is None
    assert (
        f"trial {job.trial.number} of study 'stolen' was finished elsewhere"
        in capfd.readouterr().err
    )
    assert other.trials[job.trial.number].state == TrialState.FAIL


def test_no_password_is_stored_on_runs_or_returned(tmp_path):
    # SQLite rejects user:password@ in its URL but ignores a libpq-style ?password=
    # query, so these URLs carry a password through the same code path (Optuna storage,
    # MLflow store, run tags, summary) as postgresql://host/db?password=... would.
    storage = f"sqlite:///{tmp_path}/optuna.db?password=s3cr3t-pw"
    tracking = f"sqlite:///{tmp_path}/mlflow.db?password=s3cr3t-pw"
    spec = parse_spec({**TINY, "name": "secret", "n_trials": 1, "test_episodes": 0})
    summary = run_sweep(spec, SweepOptions(root=tmp_path, storage=storage, tracking_uri=tracking))
    assert summary.finished == 1
    assert summary.storage == f"sqlite:///{tmp_path}/optuna.db?password=***"
    assert "s3cr3t" not in summary.tracking_uri
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    runs = client.search_runs([summary.experiment_id])
    assert len(runs) == 3  # the trial and its two seeds
    assert {
        r.data.tags["lander.optuna_storage"]
        for r in runs
        if r.data.tags.get("lander.kind") == "trial"
    } == {summary.storage}
    for run in runs:
        values = [*run.data.tags.values(), *run.data.params.values()]
        assert not [v for v in values if "s3cr3t" in v]
    study = optuna.load_study(study_name="secret", storage=open_storage(storage))
    assert "s3cr3t" not in repr(study.user_attrs) + repr(study.trials[0].user_attrs)


# ------------------------------------------------- one driver per study; Ray clean-up

LEASE_SPEC = """
name = "leased"
kind = "tpe"
seeds = 2
episodes = 60
loss = "area"
n_trials = 2
[agent]
preset = "untuned"
overrides = { hidden = [8, 8], batch_size = 8, replay_capacity = 500 }
[search_space]
lr = { type = "float", low = 1e-4, high = 1e-2, log = true }
[bootstrap]
n_resamples = 500
[parallel]
trials_in_flight = 1
seeds_per_task = 2
"""


def _ray_session_processes(session_dir):
    from studies.ray_reaper import session_processes

    return session_processes(session_dir)


def test_a_second_driver_on_a_running_study_is_refused(tmp_path):
    import socket
    import threading

    data = {**TINY, "name": "two-drivers", "n_trials": 2, "test_episodes": 0, "episodes": 30}
    data["parallel"] = {"trials_in_flight": 1, "seeds_per_task": 2}
    spec = parse_spec(data)
    first = StudyDriver(spec, SweepOptions(root=tmp_path))
    results = []
    thread = threading.Thread(target=lambda: results.append(first.run()))
    thread.start()
    try:
        watcher = open_storage(f"sqlite:///{tmp_path}/optuna.db")
        running: list[int] = []
        deadline = time.time() + 300
        while not running and thread.is_alive() and time.time() < deadline:
            time.sleep(0.5)
            trials = optuna.load_study(study_name="two-drivers", storage=watcher).trials
            running = [t.number for t in trials if t.state == TrialState.RUNNING]
        assert running
        with pytest.raises(StudyError) as info:
            run_sweep(spec, SweepOptions(root=tmp_path))  # a second, real driver
        message = str(info.value)
        assert "\n" not in message and "is being run by another driver" in message
        assert f"host {socket.gethostname()}, pid {os.getpid()}, last seen" in message
    finally:
        thread.join(timeout=600)
    # The first driver was not disturbed: it finished every trial, none interrupted.
    assert len(results) == 1 and results[0].finished == 2
    trials = optuna.load_study(study_name="two-drivers", storage=watcher).trials
    assert [t.state for t in trials] == [TrialState.COMPLETE, TrialState.COMPLETE]
    assert not [t for t in trials if t.user_attrs.get("interrupted")]


@pytest.mark.slow  # a driver of its own, with its own Ray: about 80 s
def test_a_second_driver_is_refused_and_a_killed_drivers_ray_is_reaped(tmp_path):
    import socket
    import tomllib

    spec_path = tmp_path / "leased.toml"
    spec_path.write_text(LEASE_SPEC)
    storage = f"sqlite:///{tmp_path}/optuna.db"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local Ray
    log = (tmp_path / "driver.log").open("w")
    lander = Path(sys.executable).parent / "lander"
    proc = subprocess.Popen(
        [str(lander), "sweep", str(spec_path), "--root", str(tmp_path)],
        stdout=log,
        stderr=subprocess.STDOUT,
        env=env,
    )
    try:
        watcher, running = None, []
        deadline = time.time() + 300
        while time.time() < deadline and proc.poll() is None and not running:
            time.sleep(1.0)
            try:
                watcher = watcher or open_storage(storage)
                trials = optuna.load_study(study_name="leased", storage=watcher).trials
            except Exception:
                continue
            running = [t.number for t in trials if t.state == TrialState.RUNNING]
        assert running, (tmp_path / "driver.log").read_text()[-3000:]
        sessions = list(Path("/tmp/ray").glob(f"session_*_{proc.pid}"))
        assert len(sessions) == 1, sessions
        session_dir = str(sessions[0])
        assert _ray_session_processes(session_dir)  # Ray is up
        # The second driver, while the first is running: one clear line, nothing touched.
        spec = parse_spec(tomllib.loads(LEASE_SPEC))
        with pytest.raises(StudyError) as info:
            run_sweep(spec, SweepOptions(root=tmp_path))
        message = str(info.value)
        assert "\n" not in message and "being run by another driver" in message
        assert f"host {socket.gethostname()}, pid {proc.pid}, last seen" in message
        trials = optuna.load_study(study_name="leased", storage=watcher).trials
        assert not [t for t in trials if t.user_attrs.get("interrupted")]
        assert [t.number for t in trials if t.state == TrialState.RUNNING] == running
        assert proc.poll() is None  # the first driver is still alive
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
        log.close()
    # The Ray it started goes within seconds (its watchdog notices the driver is gone).
    deadline = time.time() + 20
    while _ray_session_processes(session_dir) and time.time() < deadline:
        time.sleep(0.5)
    left = [" ".join(p.cmdline())[:80] for p in _ray_session_processes(session_dir)]
    assert not left
    # The dead driver's lease does not block a resume on this host: it runs at once.
    summary = run_sweep(spec, SweepOptions(root=tmp_path))
    assert summary.finished == 2
    after = optuna.load_study(study_name="leased", storage=open_storage(storage)).trials
    assert {t.user_attrs.get("retry_of") for t in after} - {None} == set(running)


def test_a_tpe_study_with_nothing_new_to_try_stops_instead_of_repeating(tmp_path):
    data = {**TINY, "name": "one-choice", "test_episodes": 0, "n_trials": 3}
    data["search_space"] = {"gamma": {"type": "categorical", "choices": [0.9]}}
    data["parallel"] = {"trials_in_flight": 1, "seeds_per_task": 2}
    summary = run_sweep(parse_spec(data), SweepOptions(root=tmp_path))
    assert summary.finished == 1
    assert summary.stopped is not None and "allow_repeats = true" in summary.stopped
    study = optuna.load_study(study_name="one-choice", storage=open_storage(summary.storage))
    complete = study.get_trials(states=(TrialState.COMPLETE,))
    duplicates = [t for t in study.get_trials() if "duplicate_of" in t.user_attrs]
    assert len(complete) == 1 and len(duplicates) == 11  # asked again, a bounded number of times
    assert {t.user_attrs["duplicate_of"] for t in duplicates} == {complete[0].number}
    assert all(t.state == TrialState.FAIL for t in duplicates)
    # With repeats allowed the same configuration runs again.
    data["sampler"] = {**data["sampler"], "allow_repeats": True}
    again = run_sweep(parse_spec(data), SweepOptions(root=tmp_path, n_trials=2))
    assert again.finished == 2 and again.stopped is None
