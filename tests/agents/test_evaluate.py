"""Greedy evaluation and the lander train command."""

import json

import numpy as np
import pandas as pd
import pytest

from agents.dqn import train
from agents.evaluate import evaluate, greedy_policy
from cli.main import main
from lander.config import make_config

from .conftest import slow_descent_env
from .test_dqn import SMALL


def test_evaluation_does_not_depend_on_the_batch_size():
    result = train(SMALL, make_config("nominal"), [0, 1], 2)
    policy = greedy_policy(result.params, 1)
    t1, f1 = evaluate(policy, 25, seed=3, num_envs=4)
    _, f2 = evaluate(policy, 25, seed=3, num_envs=25)
    pd.testing.assert_frame_equal(f1, f2, check_exact=True)
    assert list(f1["episode"]) == list(range(25))
    assert t1.shape == (4, 4) and t1.attrs["episodes"] == 25
    _, f3 = evaluate(policy, 25, seed=4, num_envs=4)
    assert not f1["fuel_kg"].equals(f3["fuel_kg"])


def test_lander_train_writes_outputs_and_resumes(tmp_path, capsys):
    out = tmp_path / "run"
    args = [
        "train",
        "--preset",
        "untuned",
        "--episodes",
        "3",
        "--seeds",
        "0-1",
        "--out",
        str(out),
        "--test-episodes",
        "5",
        "--agent",
        "batch_size=16",
        "--agent",
        "hidden=[16,16,16]",
    ]
    assert main(args) == 0
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert len(episodes) == 6 and set(episodes.seed) == {0, 1}
    assert {"return", "steps", "epsilon", "fuel_kg", "success"} <= set(episodes.columns)
    assert "xy-position (m)" in (out / "test_table.md").read_text()
    assert json.loads((out / "run.json").read_text())["seeds"] == [0, 1]
    assert main(args) == 2  # refuses to overwrite
    assert "--resume" in capsys.readouterr().err
    assert main([*args, "--resume"]) == 0
    pd.testing.assert_frame_equal(episodes, pd.read_parquet(out / "episodes.parquet"))
    assert main([*args[:-4], "--agent", "batch_size=32", "--resume"]) == 2


@pytest.mark.parametrize(
    ("seeds", "expected"),
    [("0-3", [0, 1, 2, 3]), ("1,4,9", [1, 4, 9]), ("0-2,10", [0, 1, 2, 10]), ("7", [7])],
)
def test_seed_parsing(seeds, expected):
    from cli.train import parse_seeds

    assert parse_seeds(seeds) == expected


@pytest.mark.parametrize("seeds", ["x", "1,1", "0-3,2", "", "1,", "3-1", "a-b"])
def test_bad_seeds_are_refused(seeds):
    from cli.train import parse_seeds

    with pytest.raises(ValueError, match="--seeds"):
        parse_seeds(seeds)


@pytest.mark.slow
def test_reward_optimised_learns_within_300_episodes():
    from agents.config import PRESET_ENVIRONMENTS, get_preset

    scenario, overrides = PRESET_ENVIRONMENTS["reward-optimised"]
    result = train(
        get_preset("reward-optimised"), make_config(scenario, **overrides), list(range(8)), 300
    )
    curve = result.episodes.groupby("episode")["return"].mean().to_numpy()
    assert np.mean(curve[-50:]) > np.mean(curve[:50]) + 20.0


def test_evaluation_with_the_terminal_descent():
    env = slow_descent_env()
    half_thrust = lambda obs: np.full(obs.shape[0], 13)  # noqa: E731
    _, frame = evaluate(half_thrust, 4, config=env, seed=1, terminal_descent=True)
    assert (frame["guidance_status"] == "optimal").all()
    assert frame["landed"].all() and (frame["z_velocity_mps"] < 1.0).all()
    assert frame["success"].all()
    _, plain = evaluate(half_thrust, 4, config=env, seed=1)
    assert (frame["fuel_kg"] > plain["fuel_kg"]).all()  # both phases counted
    _, pushed_up = evaluate(
        half_thrust, 4, config=slow_descent_env(push_z_n=80.0), seed=1, terminal_descent=True
    )
    assert (pushed_up["guidance_status"] == "optimal").all()
    assert not pushed_up["landed"].any() and not pushed_up["success"].any()
    with pytest.raises(ValueError, match="handover"):
        evaluate(half_thrust, 2, config=make_config("nominal"), terminal_descent=True)
