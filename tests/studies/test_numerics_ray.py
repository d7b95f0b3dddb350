"""A Ray cluster that ``lander`` joins computes at the driver's arithmetic level, whatever
the environment its nodes were started in (lander.numerics, the job's runtime env).

The head here is started by ``ray start`` in a shell that asked for the native level, as a
cluster started by someone else (or by an older ``lander``) would be; the sweep's seed runs
record the level their workers computed at.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from lander import numerics
from studies.ray_reaper import reap

BIN = Path(sys.executable).parent
SPEC = Path(__file__).parents[1] / "cli" / "specs" / "b-tpe-tiny.toml"
CLEARED = (*(v for v in numerics.VARIABLES if not v.startswith("OPENBLAS_")), "RAY_ADDRESS")

pytestmark = pytest.mark.skipif(
    numerics.unavailable() is not None, reason=f"{numerics.unavailable()}"
)


def _env(**extra: str) -> dict[str, str]:
    return {**{k: v for k, v in os.environ.items() if k not in CLEARED}, **extra}


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="module")
def native_head(tmp_path_factory):
    port = _free_port()
    temp = tmp_path_factory.mktemp("ray")
    subprocess.run(
        [
            str(BIN / "ray"),
            "start",
            "--head",
            f"--port={port}",
            "--include-dashboard=false",
            f"--temp-dir={temp}",
            "--node-ip-address=127.0.0.1",
            "--num-cpus=2",
            "--disable-usage-stats",
        ],
        check=True,
        capture_output=True,
        env=_env(LANDER_NUMERICS="native"),
        timeout=120,
    )
    yield f"127.0.0.1:{port}"
    reap(str(temp))  # this cluster's processes only


def test_a_joined_clusters_workers_compute_at_the_drivers_level(native_head, tmp_path) -> None:
    done = subprocess.run(
        [
            str(BIN / "lander"),
            "sweep",
            str(SPEC),
            "--ray-address",
            native_head,
            "--root",
            str(tmp_path),
        ],
        env=_env(),
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("b-tpe-tiny")
    assert experiment is not None
    seeds = client.search_runs([experiment.experiment_id], "tags.`lander.kind` = 'seed'")
    assert len(seeds) == 4
    for run in seeds:
        tags = run.data.tags
        assert tags["lander.numerics"] == "portable", tags
        assert tags["lander.simd"].startswith("numpy X86_V3, torch AVX2, MKL AVX2"), tags
        assert "family" in tags["lander.cpu"] and "torch" in tags["lander.libraries"]
