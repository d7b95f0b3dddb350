"""Pruning: the spec's ``[pruner]``, seed tasks that report their curves, and a sweep whose
pruner must prune (PRUNED trials, cancelled tasks, tagged runs, the same pruned set twice)."""

from __future__ import annotations

import re
import warnings
from pathlib import Path
from typing import Any

import optuna
import pytest
from mlflow.tracking import MlflowClient
from optuna.trial import TrialState

from studies.losses import seed_loss
from studies.spec import SpecError, load_spec, parse_spec
from tests.cli.helpers import run_main, tree_state

SPEC = Path(__file__).parent / "specs" / "prune-tiny.toml"
WAVES = Path(__file__).parent / "specs" / "prune-waves.toml"
BASE: dict[str, Any] = {
    "name": "t",
    "kind": "tpe",
    "episodes": 50,
    "n_trials": 2,
    "search_space": {"lr": {"type": "float", "low": 1e-5, "high": 1e-3, "log": True}},
}


@pytest.mark.parametrize(
    ("pruner", "preset", "says"),
    [
        (
            {"type": "best"},
            "reward-optimised",
            "s.toml: pruner.type = 'best' is invalid; allowed: 'median', 'percentile', "
            "'successive-halving', 'hyperband', 'wilcoxon' or 'none'",
        ),
        (
            {"type": "median", "report_every": 10, "warmup": 3},
            "reward-optimised",
            "s.toml: pruner: pruner 'median' takes no argument 'warmup'; allowed: ['type', "
            "'report_every', 'n_startup_trials', 'n_warmup_steps', 'interval_steps', "
            "'n_min_trials']",
        ),
        (
            {"type": "percentile", "report_every": 10, "percentile": 150.0},
            "reward-optimised",
            "s.toml: pruner: pruner 'percentile': percentile = 150.0; allowed: a number in "
            "[0, 100]",
        ),
        (
            {"type": "percentile", "report_every": 10},
            "reward-optimised",
            "s.toml: pruner: pruner 'percentile' needs percentile; allowed: a number in [0, 100]",
        ),
        (
            # Optuna would divide by zero at the first report, mid-sweep
            {"type": "hyperband", "report_every": 10, "reduction_factor": 1},
            "reward-optimised",
            "s.toml: pruner: pruner 'hyperband': reduction_factor = 1; allowed: an integer >= 2",
        ),
        (
            {"type": "hyperband", "report_every": 10, "min_resource": 0},
            "reward-optimised",
            "s.toml: pruner: pruner 'hyperband': min_resource = 0; allowed: an integer in "
            "[1, 50] (the episodes)",
        ),
        (
            # a rung beyond the episodes is never reached: a pruner that never prunes
            {"type": "hyperband", "report_every": 10, "max_resource": 1000},
            "reward-optimised",
            "s.toml: pruner: pruner 'hyperband': max_resource = 1000; allowed: an integer in "
            "[10, 50] (the episodes), or 'auto'",
        ),
        (
            {"type": "successive-halving", "report_every": 10, "min_resource": 100},
            "reward-optimised",
            "s.toml: pruner: pruner 'successive-halving': min_resource = 100; allowed: an "
            "integer in [1, 50] (the episodes), or 'auto'",
        ),
        (
            {"type": "hyperband", "report_every": 60},
            "reward-optimised",
            "s.toml: pruner.report_every: 60 is more than the 50 episodes of a trial; "
            "allowed: 1 to 50",
        ),
        (
            {"type": "median", "report_every": 10},
            "ppo-gaudet",
            "s.toml: pruner: the ppo agent trains in one piece and cannot report its learning "
            "curve; allowed: type = 'none' for it",
        ),
        (
            {"n_startup_trials": 3},
            "reward-optimised",
            "s.toml: pruner: ['n_startup_trials'] given to no pruner (type = 'none'); "
            "allowed: set type",
        ),
        (
            {"type": "hyperband", "report_every": 10, "reduction_factor": "three"},
            "reward-optimised",
            "s.toml: pruner: reduction_factor = 'three' is not an integer; allowed: an integer",
        ),
        (
            {"type": "median", "report_every": 10, "n_startup_trials": 2.5},
            "reward-optimised",
            "s.toml: pruner: n_startup_trials = 2.5 is not an integer; allowed: an integer",
        ),
        (
            {"type": "wilcoxon"},
            "reward-optimised",
            "s.toml: parallel.seed_waves: the wilcoxon pruner decides between seed waves; "
            "allowed: 2 to 8",
        ),
    ],
)
def test_a_bad_pruner_is_one_line_naming_the_field(
    pruner: dict[str, Any], preset: str, says: str
) -> None:
    data = {**BASE, "agent": {"preset": preset}, "pruner": pruner}
    if preset == "ppo-gaudet":
        data["search_space"] = {
            "learning_rate": {"type": "float", "low": 1e-5, "high": 1e-3, "log": True}
        }
    with pytest.raises(SpecError) as err:
        parse_spec(data, "s.toml")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(says), message


@pytest.mark.parametrize(
    ("pruner", "waves", "says"),
    [
        (
            {"type": "none"},
            9,
            "s.toml: parallel.seed_waves: 9 waves for 8 seeds; allowed: 1 to 8",
        ),
        (
            {"type": "median", "report_every": 10},
            2,
            "s.toml: parallel.seed_waves: 2 with the 'median' pruner, which prunes on "
            "learning curves; allowed: 1 (or pruner type = 'wilcoxon')",
        ),
        (
            {"type": "wilcoxon", "report_every": 5},
            2,
            "s.toml: pruner.report_every: not used by the wilcoxon pruner, which is told each "
            "seed's loss as its wave finishes; allowed: leave it out",
        ),
    ],
)
def test_bad_seed_waves_are_one_line(pruner: dict[str, Any], waves: int, says: str) -> None:
    data = {**BASE, "pruner": pruner, "parallel": {"seed_waves": waves}}
    with pytest.raises(SpecError) as err:
        parse_spec(data, "s.toml")
    assert str(err.value) == says


def test_resource_pruners_default_to_the_spec_budget() -> None:
    spec = parse_spec({**BASE, "pruner": {"type": "hyperband", "report_every": 10}})
    pruner = spec.make_pruner()
    assert isinstance(pruner, optuna.pruners.HyperbandPruner)
    assert pruner._min_resource == 10
    assert pruner._max_resource == 50
    assert "pruner" in spec.fingerprint()
    assert "pruner" not in parse_spec(BASE).fingerprint()  # stored studies keep matching


def test_the_wilcoxon_pruner_is_built_without_an_experimental_warning() -> None:
    data = {**BASE, "pruner": {"type": "wilcoxon"}, "parallel": {"seed_waves": 2}}
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a sweep's console should not print Optuna's warning
        pruner = parse_spec(data).make_pruner()
    assert isinstance(pruner, optuna.pruners.WilcoxonPruner)


def _sweep(root: Path, capsys: pytest.CaptureFixture[str]) -> str:
    result = run_main(["sweep", str(SPEC), "--root", str(root)], capsys)
    assert result.code == 0, result.err
    return result.out


def _pruned_set(root: Path) -> list[tuple[int, int, dict[str, Any]]]:
    study = optuna.load_study(study_name="prune-tiny", storage=f"sqlite:///{root / 'optuna.db'}")
    return [
        (t.number, t.user_attrs["pruned_at_episode"], t.params)
        for t in study.get_trials(states=(TrialState.PRUNED,))
    ]


@pytest.mark.usefixtures("local_ray")
def test_a_sweep_prunes_cancels_and_tags_and_prunes_the_same_trials_again(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = load_spec(SPEC)
    out = _sweep(tmp_path / "a", capsys)
    storage = f"sqlite:///{tmp_path / 'a' / 'optuna.db'}"
    study = optuna.load_study(study_name="prune-tiny", storage=storage)
    states = [t.state for t in study.trials]
    pruned = [t for t in study.trials if t.state == TrialState.PRUNED]
    assert len(states) == 5 and states.count(TrialState.COMPLETE) >= 1 and pruned
    assert f"5 trials finished ({len(pruned)} of them pruned)" in out
    client = MlflowClient(f"sqlite:///{tmp_path / 'a' / 'mlflow.db'}")
    eid = client.get_experiment_by_name("prune-tiny").experiment_id  # type: ignore[union-attr]
    cut_short = 0
    for t in pruned:
        # the value it was pruned at is its last report, the bootstrap score of that step
        step = t.user_attrs["pruned_at_episode"]
        assert t.intermediate_values[step] == t.value
        assert max(t.intermediate_values) == step < spec.episodes
        parent = client.get_run(t.user_attrs["mlflow_run_id"])
        assert parent.info.status == "KILLED"
        assert parent.data.tags["lander.pruned"] == "true"
        children = client.search_runs([eid], f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'")
        assert children and all(c.data.tags["lander.pruned"] == "true" for c in children)
        for child in children:  # the task was cancelled at that report: the curves so far
            history = client.get_metric_history(child.info.run_id, "episode_return")
            assert child.info.status == "KILLED"
            assert [m.step for m in history] == list(range(1, step + 1))
            cut_short += 1
    assert cut_short == 2 * len(pruned)
    # a complete trial's reports are the loss of its curves so far, scored over the seeds
    complete = next(t for t in study.trials if t.state == TrialState.COMPLETE)
    assert sorted(complete.intermediate_values) == list(range(1, spec.episodes + 1))
    seeds = client.search_runs(
        [eid], f"tags.`mlflow.parentRunId` = '{complete.user_attrs['mlflow_run_id']}'"
    )
    curves = {
        int(r.data.tags["lander.seed"]): [
            m.value for m in client.get_metric_history(r.info.run_id, "episode_return")
        ]
        for r in seeds
    }
    assert complete.value == pytest.approx(complete.intermediate_values[spec.episodes])
    losses_at_3 = [seed_loss(curves[s][:3], spec.loss) for s in sorted(curves)]
    assert min(losses_at_3) <= complete.intermediate_values[3]  # an upper CI bound
    # export never mixes pruned trials in unless asked
    before = tree_state(tmp_path / "a")
    exported = run_main(["export", "prune-tiny", "--root", str(tmp_path / "a")], capsys)
    assert exported.code == 0 and "PRUNED" not in exported.out and "COMPLETE" in exported.out
    listed = run_main(["export", "prune-tiny", "--root", str(tmp_path / "a"), "--all"], capsys)
    assert re.search(r"\|\s*PRUNED\s*\|", listed.out), listed.out
    # a pruned trial's loss is another kind of number, and the table says so
    assert listed.out.rstrip().endswith("not a finished trial's score.")
    assert tree_state(tmp_path / "a") == before
    # one trial in flight: the same spec and seeds prune the same trials at the same step
    _sweep(tmp_path / "b", capsys)
    assert _pruned_set(tmp_path / "b") == _pruned_set(tmp_path / "a")


@pytest.mark.usefixtures("local_ray")
def test_the_wilcoxon_pruner_stops_a_trial_between_seed_waves(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    result = run_main(["sweep", str(WAVES), "--root", str(tmp_path)], capsys)
    assert result.code == 0, result.err
    spec = load_spec(WAVES)
    study = optuna.load_study(
        study_name="prune-waves", storage=f"sqlite:///{tmp_path / 'optuna.db'}"
    )
    client = MlflowClient(f"sqlite:///{tmp_path / 'mlflow.db'}")
    eid = client.get_experiment_by_name("prune-waves").experiment_id  # type: ignore[union-attr]

    def seed_runs(t: Any) -> list[Any]:
        query = f"tags.`mlflow.parentRunId` = '{t.user_attrs['mlflow_run_id']}'"
        return client.search_runs([eid], query)

    pruned = [t for t in study.trials if t.state == TrialState.PRUNED]
    complete = [t for t in study.trials if t.state == TrialState.COMPLETE]
    assert pruned and complete
    for t in pruned:  # decided after the first wave: the second never started
        assert t.user_attrs["pruned_at_seeds"] == 2
        assert sorted(t.intermediate_values) == [0, 1]
        runs = seed_runs(t)
        assert sorted(int(r.data.tags["lander.seed"]) for r in runs) == sorted(spec.seed_list[:2])
        assert all(r.data.tags["lander.pruned"] == "true" for r in runs)
    for t in complete:  # every seed reported at its index, with its own loss
        assert sorted(t.intermediate_values) == [0, 1, 2, 3]
        runs = {int(r.data.tags["lander.seed"]): r for r in seed_runs(t)}
        for index, seed in enumerate(spec.seed_list):
            assert t.intermediate_values[index] == runs[seed].data.metrics["loss"]


@pytest.mark.slow
@pytest.mark.usefixtures("local_ray")
def test_a_killed_driver_with_pruned_complete_and_running_trials_resumes_to_the_count(
    tmp_path: Path,
) -> None:
    """SIGKILL the driver while a trial runs after one completed and one was pruned; the
    rerun keeps both, retries the running one, and ends at the trial count, nothing twice."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from studies.engine import SweepOptions, open_storage, run_sweep

    storage = f"sqlite:///{tmp_path / 'optuna.db'}"
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}  # its own local Ray
    with (tmp_path / "driver.log").open("w") as log:
        proc = subprocess.Popen(
            [sys.executable, "-m", "cli.main", "sweep", str(SPEC), "--root", str(tmp_path)],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
            env=env,
        )
        watcher = None
        try:
            deadline = time.time() + 420
            while time.time() < deadline and proc.poll() is None:
                time.sleep(1.0)
                try:
                    watcher = watcher or open_storage(storage)
                    states = [
                        t.state
                        for t in optuna.load_study(
                            study_name="prune-tiny", storage=watcher
                        ).get_trials(deepcopy=False)
                    ]
                except Exception:
                    continue
                if TrialState.PRUNED in states and TrialState.RUNNING in states:
                    break
            else:
                pytest.fail("the sweep never had a pruned and a running trial at once")
        finally:
            os.killpg(proc.pid, signal.SIGKILL)  # the driver and the Ray it started
            proc.wait()
    before = optuna.load_study(study_name="prune-tiny", storage=storage).trials
    kept = {t.number: t.state for t in before if t.state.is_finished()}
    running = [t.number for t in before if t.state == TrialState.RUNNING]
    assert TrialState.PRUNED in kept.values() and running
    summary = run_sweep(load_spec(SPEC), SweepOptions(root=tmp_path))
    after = optuna.load_study(study_name="prune-tiny", storage=storage).trials
    assert {t.number: t.state for t in after if t.number in kept} == kept
    counted = [t for t in after if t.state in (TrialState.COMPLETE, TrialState.PRUNED)]
    assert len(counted) == 5 == summary.finished
    assert {t.user_attrs.get("retry_of") for t in after} - {None} == set(running)
    client = MlflowClient(summary.tracking_uri)
    parents = client.search_runs([summary.experiment_id], "tags.`lander.kind` = 'trial'")
    closed = [p for p in parents if p.data.tags.get("lander.interrupted") != "true"]
    assert sorted(p.data.tags["lander.trial"] for p in closed) == sorted(
        str(t.number) for t in counted
    )


@pytest.mark.usefixtures("local_ray")
def test_a_trial_at_its_last_report_is_never_pruned(tmp_path: Path) -> None:
    """With one report, at the last episode, the strictest pruner prunes nothing: the
    trials are trained by then (the same spec reporting earlier does prune, above)."""
    import tomllib

    from studies.engine import SweepOptions, run_sweep

    data = tomllib.loads(SPEC.read_text())
    data.update(name="prune-last", n_trials=3, episodes=3)
    data["pruner"] = {**data["pruner"], "report_every": 3}
    summary = run_sweep(parse_spec(data), SweepOptions(root=tmp_path))
    study = optuna.load_study(
        study_name="prune-last", storage=f"sqlite:///{tmp_path / 'optuna.db'}"
    )
    assert [t.state for t in study.trials] == [TrialState.COMPLETE] * 3
    assert all(sorted(t.intermediate_values) == [3] for t in study.trials)
    assert summary.pruned == 0


def test_the_area_loss_needs_two_episodes_per_report() -> None:
    data = {**BASE, "loss": "area", "pruner": {"type": "median", "report_every": 1}}
    with pytest.raises(SpecError) as err:
        parse_spec(data, "s.toml")
    assert str(err.value) == (
        "s.toml: pruner.report_every: 1 with loss = 'area' (the area under a curve needs 2 "
        "episodes); allowed: 2 to 50"
    )
    data["pruner"]["report_every"] = 2
    assert parse_spec(data).pruner.report_every == 2
