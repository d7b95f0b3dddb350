"""Pareto selection against brute force, which runs count, the table, and lander pareto."""

import numpy as np
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from cli.main import main
from studies.pareto import front_table, pareto_front, runs_frame, write_table


def brute_force(values: np.ndarray) -> set[int]:
    keep = set()
    for i, vi in enumerate(values):
        if np.isnan(vi).any():
            continue
        dominated = any(
            not np.isnan(vj).any() and (vj <= vi).all() and (vj < vi).any()
            for j, vj in enumerate(values)
            if j != i
        )
        if not dominated:
            keep.add(i)
    return keep


@pytest.mark.parametrize("seed", range(5))
def test_front_matches_brute_force_with_ties_duplicates_and_nan(seed):
    rng = np.random.default_rng(seed)
    values = rng.integers(0, 4, size=(60, 3)).astype(float)  # coarse: many ties
    values[5] = values[7] = 0.0  # exact duplicates, both on the front
    values[11, 1] = np.nan
    df = pd.DataFrame(values, columns=["a", "b", "c"])
    front = pareto_front(df, ["a", "b", "c"])
    assert set(front.index) == brute_force(values)
    assert front.attrs["dropped_nan"] == 1
    assert {5, 7} <= set(front.index)  # identical rows stay together


def test_maximize_and_errors():
    df = pd.DataFrame({"cost": [1.0, 2.0, 3.0], "gain": [1.0, 5.0, 5.0]})
    front = pareto_front(df, ["cost", "gain"], maximize=["gain"])
    assert list(front.index) == [0, 1]
    with pytest.raises(KeyError, match="available"):
        pareto_front(df, ["nope"])


def test_front_table_columns_order_and_formats(tmp_path):
    df = pd.DataFrame(
        {
            "run_id": ["b", "a", "c"],
            "pretrain": [0, 1, 1],
            "init": [2, 3, 3],
            "seed": [4, 5, 6],
            "mean_xy_position_m": [2.0, 1.0, 2.0],
            "max_xy_position_m": [5.0, 6.0, 7.0],
        }
    )
    table = front_table(df, ["mean_xy_position_m"])
    assert list(table.columns) == [
        "Run ID",
        "Pre. Run",
        "Init. Run",
        "Seed",
        "mean xy-position (m)",
        "max xy-position (m)",
    ]
    # Best first on the first objective; a tie goes by run id; each row keeps its run.
    assert table["Run ID"].tolist() == ["a", "b", "c"]
    assert table["Seed"].tolist() == [5, 4, 6]
    flipped = front_table(df, ["mean_xy_position_m"], maximize=["mean_xy_position_m"])
    assert flipped["Run ID"].tolist() == ["b", "c", "a"]
    for fmt, marker in (("md", "|"), ("csv", ","), ("tex", "\\begin{tabular}"), ("html", "<table")):
        text = write_table(table, fmt, tmp_path / f"t.{fmt}")
        assert marker in text and (tmp_path / f"t.{fmt}").read_text() == text


KEYS = ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg")
OBJECTIVES = [f"{s}_{k}" for k in KEYS[:3] for s in ("mean", "max")]


def _seed_run(client, exp, parent, trial, seed, values, status="FINISHED", **tags):
    run = client.create_run(
        exp,
        tags={
            "lander.kind": "seed",
            "lander.trial": str(trial),
            "lander.seed": str(seed),
            "mlflow.parentRunId": parent,
            **tags,
        },
    )
    for key, value in values.items():
        client.log_metric(run.info.run_id, f"test_{key}", value)
    client.set_terminated(run.info.run_id, status)
    return run.info.run_id


def make_store(tmp_path, name="grid", trial_tags=None):
    """A study's runs as the engine records them: 3 complete trials x 4 seeds that count,
    and dominating seed runs that must never count: of an interrupted trial, of a failed
    trial, of a trial run still RUNNING (an orphan), a diverged seed run, and a seed run
    tagged interrupted under a FINISHED trial run.

    Returns (tracking URI, {counted run id: metrics}, {excluded run id: why}).
    """
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    found = client.get_experiment_by_name(name)
    exp = (
        found.experiment_id
        if found
        else client.create_experiment(name, artifact_location=(tmp_path / "a").as_uri())
    )
    rng = np.random.default_rng(0)
    counted, excluded = {}, {}

    def trial_run(trial, status, **tags):
        run = client.create_run(
            exp,
            tags={"lander.kind": "trial", "lander.trial": str(trial), **(trial_tags or {}), **tags},
        )
        client.log_metric(run.info.run_id, "loss", float(trial))
        if status != "RUNNING":
            client.set_terminated(run.info.run_id, status)
        return run.info.run_id

    for trial in range(3):
        parent = trial_run(trial, "FINISHED", **{"lander.state": "COMPLETE"})
        for seed in range(4):
            values = {
                f"{stat}_{key}": float(rng.uniform(1, 10))
                for key in KEYS
                for stat in ("mean", "max")
            }
            counted[_seed_run(client, exp, parent, trial, seed, values)] = values
    best = {f"{stat}_{key}": 0.5 for key in KEYS for stat in ("mean", "max")}
    parent = trial_run(3, "KILLED", **{"lander.interrupted": "true"})
    rid = _seed_run(client, exp, parent, 3, 0, best, **{"lander.interrupted": "true"})
    excluded[rid] = "interrupted trial"
    parent = trial_run(4, "FAILED", **{"lander.state": "FAIL"})
    excluded[_seed_run(client, exp, parent, 4, 0, best)] = "failed trial"
    parent = trial_run(5, "RUNNING")
    excluded[_seed_run(client, exp, parent, 5, 0, best)] = "orphan"
    parent = trial_run(6, "FINISHED", **{"lander.state": "COMPLETE"})
    excluded[_seed_run(client, exp, parent, 6, 0, best, status="FAILED")] = "diverged"
    parent = trial_run(7, "FINISHED", **{"lander.state": "COMPLETE"})
    rid = _seed_run(client, exp, parent, 7, 0, best, **{"lander.interrupted": "true"})
    excluded[rid] = "interrupted seed run"
    return uri, counted, excluded


def test_runs_frame_has_the_configuration_tags_and_the_test_metrics(tmp_path):
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    exp = client.create_experiment("f", artifact_location=(tmp_path / "a").as_uri())
    tags = {"lander.kind": "cell", "lander.pretrain": "2", "lander.init": "0", "lander.seed": "1"}
    rid = client.create_run(exp, tags={**tags, "lander.node": "n1"}).info.run_id
    client.log_metric(rid, "test_mean_fuel_kg", 3.5)
    client.log_metric(rid, "test_success_rate", 0.25)
    client.log_metric(rid, "loss", 9.0)  # not a test statistic: left out
    other = client.create_run(exp, tags={"lander.kind": "seed", "lander.trial": "t7"})
    frame = runs_frame([client.get_run(rid), client.get_run(other.info.run_id)])
    assert set(frame.columns) == {
        "run_id",
        "pretrain",
        "init",
        "seed",
        "trial",
        "mean_fuel_kg",
        "success_rate",
    }
    first = frame.iloc[0]
    assert (first["run_id"], first["pretrain"], first["init"], first["seed"]) == (rid, 2, 0, 1)
    assert (first["mean_fuel_kg"], first["success_rate"]) == (3.5, 0.25)
    assert frame.iloc[1]["trial"] == "t7"  # a tag that is no number stays text


def test_lander_pareto_counts_only_complete_trials(tmp_path, capsys):
    uri, counted, excluded = make_store(tmp_path)
    out = tmp_path / "front.csv"
    argv = ["pareto", "--experiment", "grid", "--tracking-uri", uri, "--format", "csv"]
    assert main([*argv, "--out", str(out), "--plot", str(tmp_path / "front.png")]) == 0
    printed = capsys.readouterr().out
    assert f"wrote {out}" in printed
    table = pd.read_csv(out)
    ids = list(counted)
    values = np.array([[counted[r][o] for o in OBJECTIVES] for r in ids])
    expected = {ids[i] for i in brute_force(values)}
    assert set(table["Run ID"]) == expected
    assert not set(table["Run ID"]) & set(excluded)
    assert f"{len(expected)} of {len(counted)} runs on the front" in printed
    # Every row's numbers are its own run's.
    for _, row in table.iterrows():
        recorded = counted[row["Run ID"]]
        assert row["mean z-velocity (m/s)"] == pytest.approx(recorded["mean_z_velocity_mps"])
        assert row["max fuel (kg)"] == pytest.approx(recorded["max_fuel_kg"])
    assert table["mean xy-position (m)"].is_monotonic_increasing
    assert (tmp_path / "front.png").stat().st_size > 1000


def test_an_interrupted_trials_seed_run_is_never_on_the_front(tmp_path, capsys):
    uri, _, excluded = make_store(tmp_path)
    interrupted = next(r for r, why in excluded.items() if why == "interrupted trial")
    # Its metrics dominate every run, so it would be the whole front if it counted.
    argv = ["pareto", "--experiment", "grid", "--tracking-uri", uri, "--format", "csv"]
    assert main([*argv, "--objectives", "mean_xy_pos"]) == 0
    printed = capsys.readouterr().out
    assert interrupted not in printed
    assert "1 of 12 runs on the front" in printed


def test_lander_pareto_errors(tmp_path, capsys):
    uri, _, _ = make_store(tmp_path)
    assert main(["pareto", "--experiment", "nope", "--tracking-uri", uri]) == 2
    assert "available: ['Default', 'grid']" in capsys.readouterr().err
    argv = ["pareto", "--experiment", "grid", "--tracking-uri", uri]
    assert main([*argv, "--objectives", "mean_speed"]) == 2
    assert "--objectives: ['mean_speed'] are not recorded" in capsys.readouterr().err
    assert main([*argv, "--filter", "tags.`lander.trial` = '9'"]) == 2
    assert "match" in capsys.readouterr().err
