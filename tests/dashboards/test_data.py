"""The report's data layer on real MLflow runs: configuration order and names, learning
curves, the reward-hacking line of runs that kept only counts, and why an experiment without
finished runs has no report."""

from pathlib import Path

import numpy as np
import pytest
from mlflow.tracking import MlflowClient

from dashboards.data import group_configs, hacking_line, learning_curves
from tests.cli.helpers import run_main, tree_state


@pytest.fixture
def store(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    exp = client.create_experiment("d", artifact_location=(tmp_path / "a").as_uri())

    def run(tags, metrics=None, history=None, status="FINISHED"):
        rid = client.create_run(exp, tags=tags).info.run_id
        for key, value in (metrics or {}).items():
            client.log_metric(rid, key, value)
        for step, value in enumerate(history or []):
            client.log_metric(rid, "episode_return", float(value), step=step)
        if status != "RUNNING":
            client.set_terminated(rid, status)
        return client.get_run(rid)

    return client, run


def test_trials_are_ordered_by_loss_and_seeds_by_seed(store):
    _, run = store
    trials = [
        run({"lander.kind": "trial", "lander.trial": t}, {"loss": loss})
        for t, loss in (("a", 2.0), ("b", 0.5), ("c", 1.0))
    ]
    seeds = [
        run({"lander.kind": "seed", "lander.trial": t, "lander.seed": s})
        for t, s in (("a", "0"), ("b", "1"), ("b", "0"), ("c", "0"), ("z", "0"))
    ]
    configs = group_configs(seeds, trials, grid=False)
    # "z" has no trial run (so no loss): it goes last.
    assert [c.label for c in configs] == ["trial b", "trial c", "trial a", "trial z"]
    assert [r.data.tags["lander.seed"] for r in configs[0].runs] == ["0", "1"]
    assert configs[0].parent_run == trials[1].info.run_id and configs[-1].parent_run is None


def test_population_members_are_named_members(store):
    _, run = store
    tags = {"lander.kind": "trial", "lander.pbt.scheduler": "pbt"}
    members = [run({**tags, "lander.trial": m}, {"loss": loss}) for m, loss in (("0", 3), ("1", 1))]
    seeds = [run({"lander.kind": "seed", "lander.trial": m, "lander.seed": "0"}) for m in "01"]
    assert [c.label for c in group_configs(seeds, members, grid=False)] == ["member 1", "member 0"]


def test_a_population_with_no_finished_member_says_so_in_one_line(store, tmp_path, capsys):
    # `lander report` on a population stopped before any member finished: its member runs
    # are KILLED (a stopped driver) or RUNNING (a killed one), their seed runs unfinished.
    _, run = store
    tags = {"lander.kind": "trial", "lander.pbt.scheduler": "pbt"}
    for member, status in (("0", "KILLED"), ("1", "RUNNING"), ("2", "FAILED")):
        parent = run({**tags, "lander.trial": member}, status=status)
        seed = {"lander.kind": "seed", "lander.trial": member, "lander.seed": "0"}
        run({**seed, "mlflow.parentRunId": parent.info.run_id}, status="RUNNING")
    before = tree_state(tmp_path)
    argv = ["report", "--experiment", "d", "--out", str(tmp_path / "report")]
    outcome = run_main([*argv, "--tracking-uri", f"sqlite:///{tmp_path}/mlflow.db"], capsys)
    assert outcome.code == 2, outcome.err
    assert outcome.error_lines == [
        "lander report: error: --experiment 'd' has no finished members yet (2 unfinished); "
        "rerun its sweep to finish them, then report"
    ]
    assert tree_state(tmp_path) == before and not Path(tmp_path / "report").exists()


def test_grid_cells_are_ordered_by_mean_xy_position(store):
    _, run = store
    cells = [
        run(
            {"lander.kind": "cell", "lander.pretrain": p, "lander.init": i, "lander.seed": s},
            {"test_mean_xy_position_m": xy},
        )
        for p, i, s, xy in (("0", "0", "0", 5.0), ("0", "0", "1", 7.0), ("1", "0", "0", 2.0))
    ]
    configs = group_configs(cells, [], grid=True)
    assert [c.label for c in configs] == ["pretrain 1, init 0", "pretrain 0, init 0"]
    assert [len(c.runs) for c in configs] == [1, 2]


def test_learning_curves_are_the_mean_and_std_of_each_seeds_moving_average(store):
    client, run = store
    a = [float(k) for k in range(20)]
    b = [float(k * k % 7) for k in range(23)]  # longer: cut to the shortest seed
    configs = group_configs(
        [
            run({"lander.kind": "seed", "lander.trial": "0", "lander.seed": "0"}, history=a),
            run({"lander.kind": "seed", "lander.trial": "0", "lander.seed": "1"}, history=b),
            run({"lander.kind": "seed", "lander.trial": "1", "lander.seed": "0"}, history=[1.0]),
        ],
        [],
        grid=False,
    )
    curves, window = learning_curves(client, configs, window=150)
    assert window == 2  # 20 episodes: a tenth of them
    assert [c.label for c in curves] == ["trial 0"]  # one episode is no curve
    pairs_a = [(a[k] + a[k + 1]) / 2 for k in range(19)]
    pairs_b = [(b[k] + b[k + 1]) / 2 for k in range(19)]
    (curve,) = curves
    assert curve.seeds == 2
    assert curve.episode.tolist() == list(range(2, 21))
    np.testing.assert_allclose(
        curve.mean, [(x + y) / 2 for x, y in zip(pairs_a, pairs_b, strict=True)]
    )
    np.testing.assert_allclose(
        curve.std, [abs(x - y) / 2 for x, y in zip(pairs_a, pairs_b, strict=True)]
    )


def test_hacking_line_from_recorded_counts(store):
    _, run = store
    counts = (
        {"test_landed": 2, "test_truncated": 1, "test_hard_landings": 0, "test_episodes": 10},
        {"test_landed": 1, "test_truncated": 0, "test_hard_landings": 1, "test_episodes": 5},
    )
    runs = [run({"lander.kind": "cell"}, c) for c in counts]
    assert hacking_line(None, runs) == (
        "reward hacking: 3 of 15 reached r_z <= 0, 1 truncated (hovering), 1 landed at >= 2 m/s"
    )
    partial = run({"lander.kind": "cell"}, {"test_landed": 1})
    assert hacking_line(None, [*runs, partial]).startswith("reward hacking: not recorded")
