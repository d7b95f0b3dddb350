"""The scale-out topology with real servers on loopback (slow; LANDER_INTEGRATION=1 in CI).

PostgreSQL holds the Optuna study and the MLflow backend, ``mlflow server`` serves the
tracking API, and a two-node Ray cluster (``ray start --head`` plus a second ``ray start
--address``) runs the seeds. This is the topology of docker/compose.yaml, as processes.
"""

import glob
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import textwrap
import time
import urllib.request
from pathlib import Path

import optuna
import pytest
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from studies.ray_reaper import reap

pytestmark = pytest.mark.slow
BIN = Path(sys.executable).parent
PG_USER = "lander_pg"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _pg_bin() -> Path:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if not found:
        pytest.skip("PostgreSQL is not installed; run `make system-deps`")
    return Path(found[-1]).parent


def _as_pg(*cmd: str) -> None:
    prefix = [] if os.geteuid() != 0 else ["runuser", "-u", PG_USER, "--"]
    subprocess.run([*prefix, *cmd], check=True, capture_output=True)


@pytest.fixture(scope="module")
def postgres():
    pg = _pg_bin()
    if os.geteuid() == 0 and subprocess.run(["id", PG_USER], capture_output=True).returncode:
        pytest.skip(
            f"PostgreSQL cannot run as root and user {PG_USER} is missing; run `make system-deps`"
        )
    # Outside pytest's root-only temp folder, so that the server's user can reach it.
    data = Path(tempfile.mkdtemp(prefix="lander-pg-"))
    if os.geteuid() == 0:
        shutil.chown(data, PG_USER)
    port = _free_port()
    _as_pg(str(pg / "initdb"), "-D", str(data / "db"), "-A", "trust", "-U", PG_USER)
    _as_pg(
        str(pg / "pg_ctl"),
        "-D",
        str(data / "db"),
        "-l",
        str(data / "log"),
        "-w",
        "-o",
        f"-h 127.0.0.1 -p {port} -k {data}",
        "start",
    )
    for db in ("optuna", "mlflow"):
        _as_pg(str(pg / "createdb"), "-h", "127.0.0.1", "-p", str(port), "-U", PG_USER, db)
    yield f"postgresql://{PG_USER}@127.0.0.1:{port}"
    _as_pg(str(pg / "pg_ctl"), "-D", str(data / "db"), "-m", "immediate", "stop")
    shutil.rmtree(data, ignore_errors=True)


@pytest.fixture(scope="module")
def mlflow_server(postgres, tmp_path_factory):
    port = _free_port()
    artifacts = tmp_path_factory.mktemp("artifacts")
    log = (artifacts.parent / "mlflow-server.log").open("w")
    proc = subprocess.Popen(
        [
            str(BIN / "mlflow"),
            "server",
            "--backend-store-uri",
            f"{postgres}/mlflow",
            "--artifacts-destination",
            artifacts.as_uri(),
            "--host",
            "127.0.0.1",
            "--port",
            str(port),
            "--workers",
            "1",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    url = f"http://127.0.0.1:{port}"
    for _ in range(120):
        if proc.poll() is not None:
            break
        try:
            with urllib.request.urlopen(f"{url}/health", timeout=2) as r:
                if r.status == 200:
                    break
        except OSError:
            time.sleep(1)
    else:
        proc.kill()
        log.close()
        tail = (artifacts.parent / "mlflow-server.log").read_text()[-3000:]
        pytest.fail(f"mlflow server did not start:\n{tail}")
    yield url
    proc.terminate()
    proc.wait(timeout=30)


@pytest.fixture(scope="module")
def ray_cluster(tmp_path_factory):
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    ray = str(BIN / "ray")
    common = ["--node-ip-address=127.0.0.1", "--num-cpus=1", "--disable-usage-stats"]
    subprocess.run(
        [
            ray,
            "start",
            "--head",
            f"--port={port}",
            "--include-dashboard=false",
            f"--temp-dir={temp}",
            *common,
        ],
        check=True,
        capture_output=True,
    )
    subprocess.run(
        [ray, "start", f"--address=127.0.0.1:{port}", f"--temp-dir={temp}", *common],
        check=True,
        capture_output=True,
    )
    yield f"127.0.0.1:{port}"
    # Only this cluster's processes: `ray stop` would kill every Ray on the machine,
    # a user's sweep running beside the tests included.
    reap(str(temp))


def test_sweep_through_postgres_mlflow_server_and_two_ray_nodes(
    postgres, mlflow_server, ray_cluster, tmp_path
):
    spec = tmp_path / "scale.toml"
    spec.write_text(
        textwrap.dedent("""
        name = "scale-out"
        kind = "tpe"
        seeds = 2
        episodes = 4
        loss = "area"
        n_trials = 4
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
    storage = f"{postgres}/optuna"
    proc = subprocess.run(
        [
            str(BIN / "lander"),
            "sweep",
            str(spec),
            "--storage",
            storage,
            "--tracking-uri",
            mlflow_server,
            "--ray-address",
            ray_cluster,
            "--root",
            str(tmp_path),
        ],
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    study = optuna.load_study(study_name="scale-out", storage=storage)
    assert len(study.get_trials(states=(TrialState.COMPLETE,))) == 4
    client = MlflowClient(mlflow_server)
    experiment = client.get_experiment_by_name("scale-out")
    parents = client.search_runs([experiment.experiment_id], "tags.`lander.kind` = 'trial'")
    seeds = client.search_runs([experiment.experiment_id], "tags.`lander.kind` = 'seed'")
    assert len(parents) == 4 and len(seeds) == 8
    assert len({r.data.tags["lander.node"] for r in seeds}) == 2  # both Ray nodes worked
    names = {a.path for a in client.list_artifacts(seeds[0].info.run_id)}
    assert "episodes.parquet" in names
