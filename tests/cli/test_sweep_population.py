"""``lander sweep SPEC`` with ``[parallel] trials_per_program = 2``, as a user types it:
TPE and grid trials trained two to a program, told one by one, recorded as ever."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from studies.stores import default_storage, default_tracking_uri
from tests.cli.helpers import run_main, tree_state

SPECS = Path(__file__).parent / "specs"


def _complete(root: Path, name: str) -> list[optuna.trial.FrozenTrial]:
    study = optuna.load_study(study_name=name, storage=default_storage(root))
    return [t for t in study.get_trials() if t.state == TrialState.COMPLETE]


def _check_runs(root: Path, name: str, trials: list[optuna.trial.FrozenTrial]) -> None:
    """Each trial's parent run, closed with its loss, and its two seed runs with curves."""
    client = MlflowClient(default_tracking_uri(root))
    experiment = client.get_experiment_by_name(name)
    assert experiment is not None
    for t in trials:
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.info.status == "FINISHED"
        assert parent.data.tags["lander.kind"] == "trial"
        assert parent.data.metrics["loss"] == pytest.approx(t.value, rel=1e-12)
        seeds = client.search_runs(
            [experiment.experiment_id], f"tags.mlflow.parentRunId = '{parent.info.run_id}'"
        )
        assert sorted(r.data.tags["lander.seed"] for r in seeds) == ["0", "1"]
        for run in seeds:
            assert run.info.status == "FINISHED" and run.data.tags["lander.kind"] == "seed"
            history = client.get_metric_history(run.info.run_id, "episode_return")
            assert [m.step for m in history] == [1, 2, 3]
            names = {a.path for a in client.list_artifacts(run.info.run_id)}
            assert {"episodes.parquet", "learning_curve.png"} <= names


def test_sweep_runs_a_tpe_spec_two_trials_to_a_program(
    tmp_path: Path, local_ray: None, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "r"
    swept = run_main(["sweep", str(SPECS / "pop-tpe-tiny.toml"), "--root", str(root)], capsys)
    assert swept.code == 0, swept.err
    assert "study 'pop-tpe-tiny': 4 trials finished" in swept.out
    trials = _complete(root, "pop-tpe-tiny")
    assert len(trials) == 4 and all(t.value is not None for t in trials)
    assert len({t.params["lr"] for t in trials}) == 4  # the liar kept the asks apart
    _check_runs(root, "pop-tpe-tiny", trials)
    again = run_main(["sweep", str(SPECS / "pop-tpe-tiny.toml"), "--root", str(root)], capsys)
    assert again.code == 0 and "already has 4 of 4 trials; nothing to run" in again.out


def test_sweep_runs_a_grid_spec_two_points_to_a_program(
    tmp_path: Path, local_ray: None, capsys: pytest.CaptureFixture[str]
) -> None:
    root = tmp_path / "r"
    swept = run_main(["sweep", str(SPECS / "pop-grid-tiny.toml"), "--root", str(root)], capsys)
    assert swept.code == 0, swept.err
    assert "study 'pop-grid-tiny': 4 trials finished" in swept.out
    trials = _complete(root, "pop-grid-tiny")
    points = sorted((t.params["lr"], t.params["batch_size"]) for t in trials)
    assert points == [(1e-3, 8), (1e-3, 16), (3e-3, 8), (3e-3, 16)]
    _check_runs(root, "pop-grid-tiny", trials)


def test_sweep_refuses_a_population_of_ppo_trials_in_one_line_writing_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = SPECS / "pop-bad-ppo.toml"
    before = tree_state(tmp_path)
    refused = run_main(["sweep", str(spec), "--root", str(tmp_path / "r")], capsys)
    assert refused.code == 2
    assert refused.error_lines == [
        f"lander sweep: error: {spec}: parallel.trials_per_program: 2 with the ppo agent "
        "(agent.preset = 'ppo-default'); allowed: 1 (populations train DQN agents only)"
    ]
    assert tree_state(tmp_path) == before
