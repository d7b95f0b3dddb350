"""Pareto selection against brute force, the Table 6.2 export, and lander pareto."""

import itertools

import numpy as np
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from studies.cli import main
from studies.pareto import pareto_front, table_62, write_table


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
    values[5] = values[7]  # exact duplicates
    values[11, 1] = np.nan
    df = pd.DataFrame(values, columns=["a", "b", "c"])
    front = pareto_front(df, ["a", "b", "c"])
    assert set(front.index) == brute_force(values)
    assert front.attrs["dropped_nan"] == 1
    if 5 in front.index:
        assert 7 in front.index  # identical rows stay together


def test_maximize_and_errors():
    df = pd.DataFrame({"cost": [1.0, 2.0, 3.0], "gain": [1.0, 5.0, 5.0]})
    front = pareto_front(df, ["cost", "gain"], maximize=["gain"])
    assert list(front.index) == [0, 1]
    with pytest.raises(KeyError, match="available"):
        pareto_front(df, ["nope"])


def test_table_62_and_formats(tmp_path):
    df = pd.DataFrame(
        {
            "pretrain": [0, 1],
            "init": [2, 3],
            "seed": [4, 5],
            "mean_xy_position_m": [2.0, 1.0],
            "max_xy_position_m": [5.0, 6.0],
        }
    )
    table = table_62(df, ["xy_position_m"])
    assert list(table.columns) == [
        "Pre. Run",
        "Init. Run",
        "Seed",
        "mean xy-position (m)",
        "max xy-position (m)",
    ]
    assert table["Seed"].tolist() == [5, 4]  # sorted by the first mean
    for fmt, marker in (("md", "|"), ("csv", ","), ("tex", "\\begin{tabular}"), ("html", "<table")):
        text = write_table(table, fmt, tmp_path / f"t.{fmt}")
        assert marker in text and (tmp_path / f"t.{fmt}").read_text() == text


def _store(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    exp = client.create_experiment("grid", artifact_location=(tmp_path / "a").as_uri())
    rng = np.random.default_rng(0)
    for trial, seed in itertools.product(range(3), range(4)):
        run = client.create_run(
            exp, tags={"lander.kind": "seed", "lander.trial": str(trial), "lander.seed": str(seed)}
        )
        for key in ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg"):
            for stat in ("mean", "max"):
                client.log_metric(run.info.run_id, f"test_{stat}_{key}", float(rng.uniform(0, 10)))
        client.set_terminated(run.info.run_id)
    return uri


def test_lander_pareto_end_to_end(tmp_path, capsys):
    uri = _store(tmp_path)
    out = tmp_path / "front.csv"
    assert (
        main(
            [
                "pareto",
                "--experiment",
                "grid",
                "--tracking-uri",
                uri,
                "--format",
                "csv",
                "--out",
                str(out),
                "--plot",
                str(tmp_path / "front.png"),
            ]
        )
        == 0
    )
    table = pd.read_csv(out)
    assert 1 <= len(table) <= 12 and "mean z-velocity (m/s)" in table.columns
    assert (tmp_path / "front.png").stat().st_size > 1000
    assert "runs on the front" in capsys.readouterr().out
    assert main(["pareto", "--experiment", "nope", "--tracking-uri", uri]) == 2
    assert "available: ['Default', 'grid']" in capsys.readouterr().err
    assert (
        main(
            ["pareto", "--experiment", "grid", "--tracking-uri", uri, "--objectives", "mean_speed"]
        )
        == 2
    )
    assert "available" in capsys.readouterr().err
    assert (
        main(
            [
                "pareto",
                "--experiment",
                "grid",
                "--tracking-uri",
                uri,
                "--filter",
                "tags.`lander.trial` = '9'",
            ]
        )
        == 2
    )
    assert "match" in capsys.readouterr().err
