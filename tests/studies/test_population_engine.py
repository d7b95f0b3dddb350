"""Population programs in the study engine (issue 17): P trials as one Ray task, told one by
one, recorded in MLflow as the trials run alone; real local Ray, SQLite Optuna and MLflow."""

import math
import sys
from typing import Any

import optuna
import pytest
import ray
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from studies.engine import StudyDriver, SweepOptions, open_storage, run_sweep
from studies.engine.ray_runtime import DeviceUnit, Launcher, check_gpus
from studies.errors import StudyError
from studies.spec import SpecError, parse_spec

TINY: dict[str, Any] = {
    "name": "pop-tpe",
    "kind": "tpe",
    "seeds": 2,
    "episodes": 3,
    "loss": "area",
    "n_trials": 4,
    "agent": {
        "preset": "untuned",
        "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
    },
    "search_space": {
        "lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
        "hidden_2": {"type": "int", "low": 4, "high": 8, "step": 4},
    },
    "sampler": {"seed": 1, "n_startup_trials": 2},
    "bootstrap": {"n_resamples": 200},
    # trials_in_flight = 1: without programs the trials would run strictly one by one
    "parallel": {"trials_in_flight": 1, "seeds_per_task": 2, "trials_per_program": 2},
}

GRID: dict[str, Any] = {
    **TINY,
    "name": "pop-grid",
    "kind": "grid",
    "n_trials": None,
    "search_space": {},
    # layer 2 padded to 8 units and 4-row batches masked to 8 rows in a program of two
    "grid": {"hidden_2": [4, 8], "batch_size": [4, 8]},
    "parallel": {"trials_in_flight": 2, "seeds_per_task": 2, "trials_per_program": 2},
}


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


def _trials(storage: str, name: str) -> list[optuna.trial.FrozenTrial]:
    return optuna.load_study(study_name=name, storage=open_storage(storage)).get_trials()


def _seed_runs(client: MlflowClient, experiment_id: str, parent: str) -> list:
    return client.search_runs([experiment_id], f"tags.mlflow.parentRunId = '{parent}'")


def _curves(client: MlflowClient, storage: str, experiment_id: str, name: str) -> dict:
    """(the trial's params, seed) -> its episode returns and mean TD losses, per episode."""
    out = {}
    for t in _trials(storage, name):
        if t.state != TrialState.COMPLETE:
            continue
        for run in _seed_runs(client, experiment_id, t.user_attrs["mlflow_run_id"]):
            key = (tuple(sorted(t.params.items())), run.data.tags["lander.seed"])
            out[key] = [
                [
                    (m.step, None if math.isnan(m.value) else m.value)  # no update yet: NaN
                    for m in client.get_metric_history(run.info.run_id, metric)
                ]
                for metric in ("episode_return", "episode_mean_td_loss")
            ]
    return out


def test_a_tpe_study_runs_its_trials_two_to_a_program(tmp_path):
    summary = run_sweep(parse_spec(TINY), SweepOptions(root=tmp_path))
    assert summary.finished == 4 and summary.best_value is not None
    trials = _trials(summary.storage, "pop-tpe")
    assert [t.state for t in trials] == [TrialState.COMPLETE] * 4
    assert all(t.value is not None for t in trials)
    # Asked two at a time (trials_in_flight = 1 would otherwise run them one by one):
    # trial 1 started before trial 0 was told, trial 2 only after both were.
    assert trials[1].datetime_start < trials[0].datetime_complete
    assert trials[2].datetime_start >= max(t.datetime_complete for t in trials[:2])
    client = MlflowClient(summary.tracking_uri)
    starts = {}
    for t in trials:
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.info.status == "FINISHED"
        assert parent.data.metrics["loss"] == pytest.approx(t.value, rel=1e-12)
        seeds = _seed_runs(client, summary.experiment_id, parent.info.run_id)
        assert sorted(r.data.tags["lander.seed"] for r in seeds) == ["0", "1"]
        for run in seeds:
            assert run.info.status == "FINISHED"
            assert run.data.tags["lander.trial"] == str(t.number)
            assert {k: v for k, v in run.data.params.items() if k in parent.data.params} == (
                parent.data.params
            )
            returns = client.get_metric_history(run.info.run_id, "episode_return")
            assert [m.step for m in returns] == [1, 2, 3]
            loss = t.user_attrs["seed_losses"][run.data.tags["lander.seed"]]
            assert run.data.metrics["loss"] == loss
            starts.setdefault(t.number // 2, set()).add(run.info.start_time)
    # Every seed of a program's trials started with the program, one start per program.
    assert [len(s) for s in starts.values()] == [1, 1]
    assert starts[0] != starts[1]


@pytest.mark.slow  # two studies of four trials: over a minute on a busy machine
def test_a_grid_point_trains_the_same_in_a_program_as_alone(tmp_path):
    together = run_sweep(parse_spec(GRID), SweepOptions(root=tmp_path / "p2"))
    alone_spec = {**GRID, "parallel": {**GRID["parallel"], "trials_per_program": 1}}
    alone = run_sweep(parse_spec(alone_spec), SweepOptions(root=tmp_path / "p1"))
    assert together.finished == alone.finished == 4
    curves = [
        _curves(MlflowClient(s.tracking_uri), s.storage, s.experiment_id, "pop-grid")
        for s in (together, alone)
    ]
    assert len(curves[1]) == 8  # 4 points x 2 seeds, each with 3 episodes of both
    assert all(len(c) == 3 for pair in curves[1].values() for c in pair)
    assert curves[0].keys() == curves[1].keys()
    # At the bounds (4-row batches masked or not) a member trains bit for bit as alone.
    at_bounds = [key for key in curves[1] if dict(key[0])["hidden_2"] == 8]
    assert len(at_bounds) == 4
    assert [curves[0][key] for key in at_bounds] == [curves[1][key] for key in at_bounds]
    # Below them its GEMMs sum over padded units in another order: agents/population.py
    # states a relative 1e-4 for the losses (no greedy action flips: exact returns).
    for key, (returns, td_losses) in curves[1].items():
        mine_returns, mine_td = curves[0][key]
        assert mine_returns == returns
        assert [e for e, _ in mine_td] == [e for e, _ in td_losses]
        assert [v for _, v in mine_td] == pytest.approx([v for _, v in td_losses], rel=1e-4)
    seed_losses = [
        {
            tuple(sorted(t.params.items())): t.user_attrs["seed_losses"]
            for t in _trials(summary.storage, "pop-grid")
        }
        for summary in (together, alone)
    ]
    assert len(seed_losses[1]) == 4  # the area under the (exact) returns: equal
    assert seed_losses[0] == seed_losses[1]


def test_a_program_a_killed_driver_left_reruns_as_retries_counted_once(tmp_path):
    spec = parse_spec({**TINY, "name": "pop-kill", "n_trials": 2})
    options = SweepOptions(root=tmp_path)
    # A driver that asked a program and died before its task ended: its two trials are
    # RUNNING, their parent runs open, no seed run written, no lease left behind.
    units = StudyDriver(spec, options).trials.next_units()
    assert len(units) == 1 and len(units[0].trials) == 2
    storage = f"sqlite:///{tmp_path}/optuna.db"
    left = [t for t in _trials(storage, "pop-kill") if t.state == TrialState.RUNNING]
    assert len(left) == 2
    summary = run_sweep(spec, options)
    after = _trials(storage, "pop-kill")
    complete = [t for t in after if t.state == TrialState.COMPLETE]
    assert summary.finished == 2 and len(complete) == 2
    interrupted = [t for t in after if t.user_attrs.get("interrupted")]
    assert sorted(t.number for t in interrupted) == [t.number for t in left]
    assert all(t.state == TrialState.FAIL for t in interrupted)
    retries = {t.user_attrs["retry_of"]: t for t in complete if "retry_of" in t.user_attrs}
    assert sorted(retries) == [t.number for t in left]
    assert all(retries[t.number].params == t.params for t in left)
    client = MlflowClient(summary.tracking_uri)
    for t in left:
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.info.status == "KILLED"
        assert parent.data.tags["lander.interrupted"] == "true"
    finished = client.search_runs(
        [summary.experiment_id], "tags.`lander.kind` = 'trial' and attributes.status = 'FINISHED'"
    )
    assert sorted(r.info.run_id for r in finished) == sorted(
        t.user_attrs["mlflow_run_id"] for t in complete
    )
    # The two retries ran as one program again.
    starts = {
        run.info.start_time
        for t in retries.values()
        for run in _seed_runs(client, summary.experiment_id, t.user_attrs["mlflow_run_id"])
    }
    assert len(starts) == 1


BAD = [
    (
        {
            "kind": "pbt",
            "pbt": {"population": 3, "interval_episodes": 2},
            "n_trials": None,
            "search_space": {"lr": TINY["search_space"]["lr"]},
        },
        "parallel.trials_per_program: 2 with kind = 'pbt'; allowed: 1",
    ),
    (
        {
            "agent": {"preset": "ppo-default"},
            "search_space": {"learning_rate": TINY["search_space"]["lr"]},
        },
        "parallel.trials_per_program: 2 with the ppo agent (agent.preset = 'ppo-default'); "
        "allowed: 1 (populations train DQN agents only)",
    ),
    (
        {"pruner": {"type": "median", "report_every": 2}},
        "parallel.trials_per_program: 2 with the 'median' pruner",
    ),
    (  # refused for the program first, not for the default report_every (100 episodes)
        {"pruner": {"type": "median"}},
        "parallel.trials_per_program: 2 with the 'median' pruner",
    ),
    (
        {"parallel": {**TINY["parallel"], "seed_waves": 2}},
        "parallel.trials_per_program: 2 with parallel.seed_waves = 2 (seed tasks only); "
        "allowed: 1 or parallel.seed_waves = 1",
    ),
    (
        {"parallel": {**TINY["parallel"], "checkpoint_every_steps": 500}},
        "parallel.trials_per_program: 2 with parallel.checkpoint_every_steps = 500",
    ),
    (
        {"sampler": {"constant_liar": False}},
        "sampler.constant_liar: false with parallel.trials_per_program: 2",
    ),
    (
        {"parallel": {**TINY["parallel"], "device": "gpu"}},
        "parallel.device: 'gpu' is unknown; allowed: ['cpu', 'cuda', 'mps']",
    ),
    (
        {"parallel": {**TINY["parallel"], "population_layout": "packed"}},
        "parallel.population_layout: 'packed' is unknown; allowed: ['padded', 'grouped']",
    ),
    (
        {"parallel": {**TINY["parallel"], "trials_per_program": 0}},
        "parallel.trials_per_program = 0 is invalid; allowed: greater than or equal to 1",
    ),
]


@pytest.mark.parametrize(("change", "message"), BAD)
def test_bad_population_settings_are_one_line_at_spec_load(change, message):
    with pytest.raises(SpecError) as caught:
        parse_spec({**TINY, **change}, "s.toml")
    text = str(caught.value)
    assert "\n" not in text and text.startswith("s.toml: ") and message in text


@pytest.mark.skipif(sys.platform == "darwin", reason="MPS exists on macOS only")
def test_a_device_this_machine_lacks_is_refused_naming_those_it_has():
    with pytest.raises(SpecError) as caught:
        parse_spec({**TINY, "parallel": {**TINY["parallel"], "device": "mps"}}, "s.toml")
    assert str(caught.value).startswith(
        "s.toml: parallel.device: 'mps' is not available on this machine; available: ['cpu'"
    )


def test_a_population_task_asks_ray_for_its_threads_and_a_gpu_ray_lacks_is_refused():
    unit = DeviceUnit(_assigned, (), ("t",), num_cpus=2.0, num_gpus=0.0)
    assert ray.get(Launcher().submit(unit)) == {"CPU": 2.0}
    have = ray.cluster_resources().get("GPU", 0.0)
    with pytest.raises(StudyError, match=f"the Ray cluster has {have:g}; allowed: a Ray"):
        check_gpus(have + 1)


def _assigned() -> dict[str, float]:
    return dict(ray.get_runtime_context().get_assigned_resources())
