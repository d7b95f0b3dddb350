"""``lander sweep`` of a population (``kind = "pbt"``): end to end through Ray Tune, with
the real Ray, Tune and MLflow; the report draws it; a killed driver's population resumes.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from lander import numerics
from lander.vocabulary import (
    CLONED_FROM_METRIC,
    EPISODE_RETURN,
    LINEAGE_FILE,
    SCHEDULE_FILE,
    SCHEDULE_PREFIX,
    TAG_PARENT,
)
from tests.cli.helpers import run_main

LANDER = Path(sys.executable).parent / "lander"
REPO = Path(__file__).resolve().parents[2]
TINY = """
name = "{name}"
kind = "pbt"
seeds = 2
episodes = {episodes}
test_episodes = 1
loss = "reward"

[agent]
preset = "untuned"
overrides = {{ hidden = [8, 8], batch_size = 8, replay_capacity = 500 }}

[env]
scenario = "nominal"
overrides = {{ max_steps = 40 }}

[search_space]
lr = {{ type = "float", low = 1e-4, high = 1e-2, log = true }}
eps_start = {{ type = "float", low = 0.1, high = 0.9 }}

[pbt]
population = 2
interval_episodes = 2
quantile = 0.5

[bootstrap]
n_resamples = 200
"""


def _members(root: Path, study: str) -> list:
    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    experiment = client.get_experiment_by_name(study)
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id], "tags.`lander.kind` = 'trial'")
    return sorted(runs, key=lambda r: int(r.data.tags["lander.trial"]))


def _artifact(client: MlflowClient, run_id: str, name: str) -> list:
    with tempfile.TemporaryDirectory() as tmp:
        return json.loads(Path(client.download_artifacts(run_id, name, tmp)).read_text())


def _returns(client: MlflowClient, parent: str, experiment_id: str) -> dict[int, list[float]]:
    seeds = client.search_runs([experiment_id], f"tags.`{TAG_PARENT}` = '{parent}'")
    out = {}
    for run in seeds:
        history = client.get_metric_history(run.info.run_id, EPISODE_RETURN)
        out[int(run.data.tags["lander.seed"])] = [
            m.value for m in sorted(history, key=lambda m: m.step)
        ]
    return out


def test_the_readme_population_runs_exploits_and_is_reported(
    tmp_path, capsys, monkeypatch, local_ray
):
    """README's two PBT lines as typed, in a new folder (the README's test leaves them to
    this one): ``lander sweep studies/specs/pbt-tiny.toml``, by the bundled spec's path, and
    ``lander report --experiment pbt-tiny --out runs/pbt-tiny-report``."""
    monkeypatch.chdir(tmp_path)
    outcome = run_main(["sweep", str(REPO / "studies" / "specs" / "pbt-tiny.toml")], capsys)
    assert outcome.code == 0, outcome.err
    root = tmp_path / "runs"  # the default --root, as a user gets it
    assert "population 'pbt-tiny': 3 of 3 members" in outcome.out
    ending = outcome.out.split("ending with ", 1)[1].split("; lineage: ", 1)[0]
    assert sorted(a.split("=")[0] for a in ending.split(", ")) == ["eps_start", "lr"]
    assert "'" not in ending  # values as a user writes them, not quoted strings
    assert "--out runs/pbt-tiny-report" in outcome.out
    assert "population:" in outcome.err  # our progress bar; Tune's own output is off
    assert "Trial status" not in outcome.err and "Trial name" not in outcome.err
    assert (root / "tune" / "pbt-tiny" / "tuner.pkl").is_file()  # Tune's storage in our root

    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    members = _members(root, "pbt-tiny")
    assert [r.info.status for r in members] == ["FINISHED"] * 3
    eid = members[0].info.experiment_id
    # Tune's trainables compute at this process's arithmetic level, and their runs say so
    here = numerics.in_force(load_torch=True)
    seed_runs = client.search_runs([eid], "tags.`lander.kind` = 'seed'")
    assert seed_runs and {r.data.tags["lander.simd"] for r in seed_runs} == {here.simd()}
    assert {r.data.tags["lander.numerics"] for r in seed_runs} == {here.mode}
    # every clone is recorded as it happened, and in the lineage of the weights it made
    made = {
        int(r.data.tags["lander.trial"]): client.get_metric_history(
            r.info.run_id, CLONED_FROM_METRIC
        )
        for r in members
    }
    assert sum(len(h) for h in made.values()) >= 1, "no member exploited another"
    lineages = {
        int(r.data.tags["lander.trial"]): _artifact(client, r.info.run_id, LINEAGE_FILE)
        for r in members
    }
    schedules = {
        int(r.data.tags["lander.trial"]): _artifact(client, r.info.run_id, SCHEDULE_FILE)
        for r in members
    }
    returns = {
        int(r.data.tags["lander.trial"]): _returns(client, r.info.run_id, eid) for r in members
    }
    cloned = [m for m, lineage in lineages.items() if lineage]
    assert cloned
    for m in cloned:
        first = lineages[m][0]
        donor, at = first["donor"], first["at_episodes"]
        # the checkpoint moved: the clone's weights trained with the donor's stretch first,
        # and its seeds' curves up to the clone are the donor's own
        assert schedules[m][0]["member"] == donor
        assert schedules[m][-1]["member"] == m and schedules[m][-1]["from_episodes"] >= at
        for seed, curve in returns[m].items():
            assert curve[:at] == returns[donor][seed][:at]
            assert len(curve) == 6
        # after the clone it explored on its own: its own streams, not the donor's
        assert any(curve[at:] != returns[donor][seed][at:] for seed, curve in returns[m].items())
    for r in members:  # the schedule as metric histories too
        assert client.get_metric_history(r.info.run_id, f"{SCHEDULE_PREFIX}lr")
        assert len(client.search_runs([eid], f"tags.`{TAG_PARENT}` = '{r.info.run_id}'")) == 2

    report = run_main(
        ["report", "--experiment", "pbt-tiny", "--out", "runs/pbt-tiny-report"], capsys
    )
    assert report.code == 0, report.err
    page = (root / "pbt-tiny-report" / "index.html").read_text()
    for anchor in ("pbt_schedules", "pbt_lineage", "pbt_members"):
        assert f'<section id="{anchor}">' in page
        assert (
            anchor == "pbt_members"
            or (root / "pbt-tiny-report" / f"{anchor}.png").stat().st_size > 0
        )

    again = run_main(["sweep", str(REPO / "studies" / "specs" / "pbt-tiny.toml")], capsys)
    assert again.code == 0 and "every member is trained; nothing to run" in again.out

    # Optuna-trial commands say what a population is instead of "0 complete trials"
    for argv in (["export", "pbt-tiny"], ["validate", "pbt-tiny", "--top-k", "1", "--seeds", "9"]):
        refused = run_main(argv, capsys)
        assert refused.code == 2, refused.out
        assert len(refused.error_lines) == 1, refused.err
        assert "study 'pbt-tiny' is a population (kind = 'pbt')" in refused.err


def _outcome(root: Path, study: str) -> dict[int, tuple]:
    """What each member ended as: lineage, schedule, clones, seed curves and loss."""
    client = MlflowClient(f"sqlite:///{root}/mlflow.db")
    members = [r for r in _members(root, study) if r.data.tags.get("lander.interrupted") != "true"]
    out = {}
    for r in members:
        rid, eid = r.info.run_id, r.info.experiment_id
        clones = sorted(
            (m.step, m.value) for m in client.get_metric_history(rid, CLONED_FROM_METRIC)
        )
        out[int(r.data.tags["lander.trial"])] = (
            r.info.status,
            r.data.tags.get("lander.pbt.lineage"),
            _artifact(client, rid, SCHEDULE_FILE),
            clones,
            _returns(client, rid, eid),
            r.data.metrics.get("loss"),
        )
    return out


BAR = re.compile(r"population:.*\| (\d+)/(\d+) ")


def _stop_when_apart(command: list[str], env: dict[str, str], sig: int) -> tuple[str, int, int]:
    """Start a sweep of 3 members perturbed every 2 episodes and send ``sig`` to its
    driver once it has made progress of its own and its bar shows the members at
    different episode counts (a total that is not a multiple of 3 x 2), the state a
    restored scheduler must make synchronous again. Returns the driver's stderr, the
    episodes its bar started from and those it showed when stopped."""
    proc = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    lines: list[str] = []
    stream = proc.stderr
    assert stream is not None
    reader = threading.Thread(target=lambda: lines.extend(iter(stream.readline, "")))
    reader.start()
    try:
        deadline, first, done = time.time() + 600, None, 0
        while time.time() < deadline and proc.poll() is None:
            bars = [m for line in list(lines) if (m := BAR.search(line))]
            if bars:
                done, total = int(bars[-1][1]), int(bars[-1][2])
                first = done if first is None else first
                if first < done < total and done % 6:
                    break
            time.sleep(0.02)
        assert proc.poll() is None, "".join(lines)[-3000:]
        proc.send_signal(sig)
        proc.wait(timeout=120)
        reader.join(timeout=30)
        assert first is not None
        return "".join(lines), first, done
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


@pytest.mark.slow
def test_a_stopped_and_a_killed_population_resume_to_the_uninterrupted_end(tmp_path):
    """SIGTERM, Ctrl-C, then a killed driver, each while the members stand one interval apart; each
    rerun restores the Tune experiment, and the population ends exactly as the same spec
    run without a stop: the same clones at the same episodes, the same schedules, curves
    and losses (perturbations synchronous after a restore, and drawn as they would have
    been)."""
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local Ray
    env["LANDER_PROGRESS_EVERY_S"] = "0"  # a bar line per report, off a terminal too
    root = tmp_path / "runs"
    base = (
        TINY.replace("population = 2", "population = 3").replace(
            "quantile = 0.5", "quantile = 0.25"
        )
        + "\n[parallel]\nthreads_per_task = 1\n"
    )
    commands = {}
    for name in ("pbt-whole", "pbt-stopped"):
        spec = tmp_path / f"{name}.toml"
        spec.write_text(base.format(name=name, episodes=10))
        commands[name] = [str(LANDER), "sweep", str(spec), "--root", str(root)]
    whole = subprocess.run(commands["pbt-whole"], capture_output=True, text=True, env=env)
    assert whole.returncode == 0, whole.stderr[-3000:]
    assert "resuming" not in whole.stderr  # a new population
    reference = _outcome(root, "pbt-whole")
    assert sum(len(o[3]) for o in reference.values()) == 4  # one clone at each of 2, 4, 6, 8

    command, tune = commands["pbt-stopped"], root / "tune" / "pbt-stopped"
    reached = 0
    for stop in (signal.SIGTERM, signal.SIGINT):  # SIGTERM takes Tune's own SIGINT path
        err, first, stopped_at = _stop_when_apart(command, env, stop)
        # a stop keeps every report the driver had (Tune saved its state on the way out)
        assert first >= reached, (first, reached)
        reached = stopped_at
        assert "run the same command to resume" in err, err[-3000:]
        # a stopped driver closes its unfinished members' runs; the rerun reopens them
        statuses = {r.info.status for r in _members(root, "pbt-stopped")}
        assert "KILLED" in statuses and statuses <= {"KILLED", "FINISHED"}, statuses
    trials = sorted(p.name for p in tune.glob("train_member_*"))
    _, first, _ = _stop_when_apart(command, env, signal.SIGKILL)  # the driver only
    assert first >= reached, (first, reached)
    again = subprocess.run(command, capture_output=True, text=True, env=env, timeout=900)
    assert again.returncode == 0, again.stderr[-3000:]
    resuming = "population 'pbt-stopped': resuming with 3 of 3 members unfinished"
    assert resuming in again.stderr, again.stderr[:300]
    assert "population 'pbt-stopped': 3 of 3 members" in again.stdout
    # Tune restored the same trials (no new population), and every member ended as in the
    # run without a stop
    assert sorted(p.name for p in tune.glob("train_member_*")) == trials
    resumed = _outcome(root, "pbt-stopped")
    assert resumed == reference
    assert all(o[0] == "FINISHED" and len(c) == 10 for o in resumed.values() for c in o[4].values())
