"""The engine's contract with a study kind, on real tiny Ray tasks and a real MLflow store.

Toy kinds stand for the kinds to come: a streaming unit that its kind cancels from a
report (pruning, #14), a unit that holds several trials (populations, #15), and a kind
whose loop it runs itself (Ray Tune, #16).
"""

from __future__ import annotations

import signal
import sys
import time
from pathlib import Path
from typing import Any

import pytest
import ray
from mlflow.tracking import MlflowClient

from studies.engine import Context, Engine, SweepInterrupted, SweepOptions, artifact_folder
from studies.kind import ExternalKind, Outcome, Progress, Unit, UnitKind


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


# ------------------------------------------------------------------ unit functions


def count_steps(path: str, steps: int):
    """A streaming unit: one line per step in ``path``, one report per step."""
    try:
        for step in range(steps):
            with open(path, "a") as f:
                f.write(f"{step}\n")
            yield step
            time.sleep(0.05)
        return f"counted {steps}"
    finally:
        with open(path, "a") as f:
            f.write("closed\n")


def population(names: list[str]) -> dict[str, int]:
    """A unit that holds several trials: one result per trial."""
    return {name: len(name) for name in names}


def crash() -> None:
    raise ValueError("a unit that crashes")


class ToyKind(UnitKind):
    tag = "toy"

    def __init__(self, tmp: Path, cancel_at: int | None, steps: int = 400, alone: bool = False):
        self.name = "toy"
        self.tmp = tmp
        self.cancel_at = cancel_at
        self.steps = steps
        self.alone = alone
        self.reports: dict[str, list[int]] = {"stopped": [], "free": []}
        self.outcomes: dict[str, Outcome] = {}
        self.results: dict[str, int] = {}
        self.launched = False

    def open(self, ctx: Context) -> None:
        self.experiment = ctx.experiment()

    def next_units(self) -> list[Unit]:
        if self.launched:
            return []
        self.launched = True
        stream = Unit(count_steps, (str(self.tmp / "stopped.txt"), self.steps), ("stopped",))
        if self.alone:
            return [stream]
        return [
            stream,
            Unit(count_steps, (str(self.tmp / "free.txt"), 3), ("free",)),
            Unit(population, (["ab", "abcd", "x"],), ("ab", "abcd", "x")),
            Unit(crash, (), ("crash",)),
        ]

    def on_report(self, unit: Unit, report: Any) -> bool:
        (name,) = unit.trials
        self.reports[str(name)].append(int(report))
        return name == "stopped" and self.cancel_at is not None and report >= self.cancel_at

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        if len(unit.trials) > 1:  # the population: one result per trial it holds
            self.results.update({t: outcome.value[t] for t in unit.trials})
        else:
            self.outcomes[str(unit.trials[0])] = outcome

    def progress(self) -> Progress:
        return Progress("toy", len(self.outcomes), 3)

    def summary(self) -> dict[str, Outcome]:
        return self.outcomes


def test_a_kind_cancels_a_streaming_unit_from_its_reports(tmp_path):
    kind = ToyKind(tmp_path, cancel_at=3)
    shown: list[Progress] = []
    outcomes = Engine(kind, SweepOptions(root=tmp_path)).run(shown.append)
    stopped, free = outcomes["stopped"], outcomes["free"]
    # Every report reached the kind in order, up to the one it cancelled on.
    assert kind.reports["stopped"] == [0, 1, 2, 3]
    assert kind.reports["free"] == [0, 1, 2]
    assert stopped.cancelled and stopped.value is None and stopped.error is None
    assert free.value == "counted 3" and not free.cancelled and free.error is None
    # The task stopped soon after the cancel (not at its 400th step), and closed up.
    lines = (tmp_path / "stopped.txt").read_text().split()
    assert lines[-1] == "closed" and len(lines) < 40
    # A crashed unit is an outcome with its error, not a crash of the engine.
    assert outcomes["crash"].error is not None and "a unit that crashes" in outcomes["crash"].reason
    # A unit that held three trials gave each its result.
    assert kind.results == {"ab": 2, "abcd": 4, "x": 1}
    assert shown[-1] == Progress("toy", 3, 3)


def test_a_streaming_unit_left_alone_runs_to_its_end(tmp_path):
    kind = ToyKind(tmp_path, cancel_at=None, steps=12, alone=True)
    outcomes = Engine(kind, SweepOptions(root=tmp_path)).run()
    assert outcomes["stopped"].value == "counted 12" and not outcomes["stopped"].cancelled
    assert kind.reports["stopped"] == list(range(12))


class _SwallowsAStop:
    """Raises SIGINT in its finaliser, where Python drops the KeyboardInterrupt (as it does
    in SQLAlchemy's weakref callbacks, where a Ctrl-C once went missing)."""

    def __del__(self) -> None:
        signal.raise_signal(signal.SIGINT)


class StoppedInAFinaliser(ToyKind):
    def on_report(self, unit: Unit, report: Any) -> bool:
        if report == 2:
            _SwallowsAStop()  # made and dropped at once: the stop is raised, then swallowed
        return super().on_report(unit, report)


def test_a_stop_swallowed_by_a_finaliser_still_stops_the_engine(tmp_path, monkeypatch):
    printed: list[Any] = []  # what Python would print as "Exception ignored in ..."
    monkeypatch.setattr(sys, "unraisablehook", printed.append)
    kind = StoppedInAFinaliser(tmp_path, cancel_at=None, steps=400, alone=True)
    with pytest.raises(SweepInterrupted):
        Engine(kind, SweepOptions(root=tmp_path)).run()
    assert printed == []  # the swallowed stop is acted on, not shown with a traceback
    # It stopped at the next turn of the loop, not after the unit's 400 steps.
    assert kind.reports["stopped"][:3] == [0, 1, 2] and len(kind.reports["stopped"]) < 40
    assert "stopped" not in kind.outcomes


# -------------------------------------------------------------- an external loop


def square(x: int) -> int:
    return x * x


class ToyTune(ExternalKind):
    """Owns its loop (as a Ray Tune kind would); the engine opened everything for it."""

    tag = "toy-tune"

    def __init__(self, stop_after: int | None = None) -> None:
        self.name = "toy-tune"
        self.stop_after = stop_after
        self.values: list[int] = []
        self.recovered = 0

    def open(self, ctx: Context) -> None:
        self.experiment = ctx.experiment()

    def run(self, ctx: Context, progress: Any) -> None:
        assert ray.is_initialized()
        remote = ray.remote(num_cpus=1)(square)
        for x in range(4):
            if self.stop_after is not None and x == self.stop_after:
                raise KeyboardInterrupt  # what SIGTERM raises in the engine's loop
            self.values.append(ray.get(remote.remote(x)))
            run = ctx.client.create_run(self.experiment.id, run_name=f"member-{x}")
            ctx.client.set_terminated(run.info.run_id, "FINISHED")
            if progress is not None:
                progress(Progress("members", x + 1, 4))

    def recover(self) -> int:
        self.recovered += 1
        return len(self.values)

    def summary(self) -> list[int]:
        return self.values


def test_an_external_kind_runs_its_own_loop_on_the_engine(tmp_path):
    kind = ToyTune()
    shown: list[Progress] = []
    assert Engine(kind, SweepOptions(root=tmp_path)).run(shown.append) == [0, 1, 4, 9]
    assert [p.done for p in shown] == [1, 2, 3, 4]
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    exp = client.get_experiment_by_name("toy-tune")
    assert exp.tags["lander.kind"] == "toy-tune" and exp.tags["lander.scheme"] == "4"
    assert len(client.search_runs([exp.experiment_id])) == 4


def test_an_interrupted_external_kind_recovers_and_says_how_many(tmp_path):
    kind = ToyTune(stop_after=2)
    with pytest.raises(SweepInterrupted) as info:
        Engine(kind, SweepOptions(root=tmp_path)).run()
    assert info.value.interrupted == 2
    assert kind.recovered == 2  # once when it started, once when it was stopped


# ---------------------------------------------------------------- the artifact rule


def test_artifacts_go_through_a_tracking_server_and_stay_local_otherwise(tmp_path):
    assert artifact_folder("http://127.0.0.1:5000", tmp_path, "s") is None
    assert artifact_folder("https://mlflow.example:443/", tmp_path, "s") is None
    local = artifact_folder(f"sqlite:///{tmp_path}/mlflow.db", tmp_path, "s")
    assert local == tmp_path.resolve() / "mlartifacts" / "s"
    assert (
        artifact_folder(f"file://{tmp_path}/mlruns", tmp_path / "r", "s")
        == (tmp_path / "r" / "mlartifacts" / "s").resolve()
    )
    # A local store: the experiment the engine creates keeps its artifacts in that folder.
    kind = ToyKind(tmp_path, cancel_at=None)
    Engine(kind, SweepOptions(root=tmp_path))
    exp = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}").get_experiment_by_name("toy")
    assert exp.artifact_location == (tmp_path / "mlartifacts" / "toy").resolve().as_uri()
    assert (tmp_path / "mlartifacts" / "toy").is_dir()


def log_note(tracking_uri: str, experiment_id: str) -> str:
    """A unit that writes an artifact, as every seed and cell unit does."""
    import tempfile

    client = MlflowClient(tracking_uri)
    run = client.create_run(experiment_id, run_name="note")
    with tempfile.TemporaryDirectory() as tmp:
        note = Path(tmp) / "note.txt"
        note.write_text("through the server")
        client.log_artifact(run.info.run_id, str(note))
    client.set_terminated(run.info.run_id, "FINISHED")
    return str(run.info.run_id)


class NoteKind(UnitKind):
    tag = "note"

    def __init__(self) -> None:
        self.name = "served"
        self.launched = False
        self.run_id: str | None = None

    def open(self, ctx: Context) -> None:
        self.ctx = ctx
        self.experiment = ctx.experiment()

    def next_units(self) -> list[Unit]:
        if self.launched:
            return []
        self.launched = True
        return [Unit(log_note, (self.ctx.tracking_uri, self.experiment.id))]

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        assert outcome.error is None, outcome.reason
        self.run_id = outcome.value

    def summary(self) -> str | None:
        return self.run_id


def test_with_a_tracking_server_the_artifacts_of_a_ray_task_go_through_it(tmp_path):
    import os
    import signal
    import socket
    import subprocess
    import sys
    import urllib.request

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    served = tmp_path / "served"
    proc = subprocess.Popen(
        [
            sys.executable, "-m", "mlflow", "server",
            "--backend-store-uri", f"sqlite:///{tmp_path / 'server.db'}",
            "--artifacts-destination", str(served),
            "--host", "127.0.0.1", "--port", str(port), "--workers", "1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )  # fmt: skip
    try:
        url = f"http://127.0.0.1:{port}"
        deadline = time.time() + 180
        while True:
            try:
                with urllib.request.urlopen(url + "/health", timeout=2):
                    break
            except OSError:
                assert time.time() < deadline and proc.poll() is None, "no MLflow server"
                time.sleep(1)
        root = tmp_path / "root"
        run_id = Engine(NoteKind(), SweepOptions(root=root, tracking_uri=url)).run()
        exp = MlflowClient(url).get_experiment_by_name("served")
        assert exp.artifact_location.startswith("mlflow-artifacts:")
        assert exp.tags["lander.scheme"] == "4"
        assert [p.read_text() for p in served.rglob("note.txt")] == ["through the server"]
        assert run_id in str(next(served.rglob("note.txt")))
        assert not (root / "mlartifacts").exists()
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=60)
