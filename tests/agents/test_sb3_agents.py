"""PPO and SB3's DQN as first-class agents: lander train, determinism, bad input."""

import tempfile

import pandas as pd
import pytest

from agents.config import AgentConfigError
from agents.registry import AGENTS, CONTINUOUS_ID, DISCRETE_ID, check_env_id, kind_of
from agents.sb3_agents import PPOConfig, SB3DQNConfig, train_sb3
from cli.main import main
from lander.config import make_config
from studies.spec import SpecError, parse_spec

SMALL_PPO = PPOConfig(n_steps=128, batch_size=32, n_epochs=2, net_arch=(16, 16))


def test_registry_knows_every_preset():
    assert kind_of("reward-optimised").name == "dqn"
    assert kind_of("ppo-default").continuous and kind_of("ppo-gaudet").name == "ppo"
    assert kind_of("sb3-dqn").env_id == DISCRETE_ID
    assert set(AGENTS) == {"dqn", "ppo", "sb3-dqn"}
    with pytest.raises(AgentConfigError, match="ppo-default"):
        kind_of("a2c")


def test_wrong_env_id_names_the_right_one():
    with pytest.raises(AgentConfigError, match=CONTINUOUS_ID):
        check_env_id("ppo-default", DISCRETE_ID)
    with pytest.raises(AgentConfigError, match=DISCRETE_ID):
        check_env_id("reward-optimised", CONTINUOUS_ID)


def test_ppo_is_deterministic_for_a_seed_and_uses_the_shared_curve_format():
    env = make_config("nominal")
    a = train_sb3("ppo", SMALL_PPO, env, [3], 3).episodes
    b = train_sb3("ppo", SMALL_PPO, env, [3], 3).episodes
    pd.testing.assert_frame_equal(a, b)
    dqn_columns = {
        "seed",
        "episode",
        "return",
        "steps",
        "epsilon",
        "mean_loss",
        "fuel_kg",
        "xy_position_m",
        "success",
        "landed",
        "truncated",
    }
    assert dqn_columns <= set(a.columns) and list(a["episode"]) == [1, 2, 3]


@pytest.mark.parametrize("algorithm", ["ppo", "dqn"])
def test_training_writes_nothing_to_the_temp_folder(algorithm, tmp_path, monkeypatch):
    # SB3 makes an SB3-<time> folder under the temp folder for a model without a logger.
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    monkeypatch.delenv("SB3_LOGDIR", raising=False)
    config = SMALL_PPO if algorithm == "ppo" else SB3DQNConfig(batch_size=16, hidden=(16, 16))
    env = make_config("nominal")
    train_sb3(algorithm, config, env, [0], 2)
    assert list(tmp_path.glob("SB3-*")) == []


@pytest.mark.parametrize("preset", ["ppo-default", "sb3-dqn"])
def test_lander_train_smoke(preset, tmp_path):
    out = tmp_path / preset
    agent = (
        ["--agent", "n_steps=128", "--agent", "batch_size=32"]
        if preset.startswith("ppo")
        else ["--agent", "batch_size=16", "--agent", "hidden=[16,16]"]
    )
    assert (
        main(
            [
                "train",
                "--preset",
                preset,
                "--episodes",
                "2",
                "--seeds",
                "0-1",
                "--out",
                str(out),
                "--test-episodes",
                "3",
                *agent,
            ]
        )
        == 0
    )
    episodes = pd.read_parquet(out / "episodes.parquet")
    assert len(episodes) == 4 and set(episodes.seed) == {0, 1}
    assert "xy-position (m)" in (out / "test_table.md").read_text()
    assert (out / "network_seed1.pt").exists()


@pytest.mark.parametrize(
    ("overrides", "match"),
    [
        ({"n_steps": 1}, "n_steps"),
        ({"gamma": 1.5}, "gamma"),
        ({"batch_size": 4096}, "batch_size"),
        ({"learning_rate": -1.0}, "learning_rate"),
        ({"activation": "gelu"}, "activation"),
    ],
)
def test_sb3_hyperparameters_are_checked_at_spec_validation(overrides, match):
    spec = {
        "name": "p",
        "kind": "tpe",
        "episodes": 3,
        "n_trials": 1,
        "agent": {"preset": "ppo-default", "overrides": overrides},
        "search_space_fn": "sample_ppo_params",
    }
    with pytest.raises(SpecError, match=match):
        parse_spec(spec, "ppo.toml")


def test_spec_env_id_must_fit_the_agent():
    spec = {
        "name": "p",
        "kind": "tpe",
        "episodes": 3,
        "n_trials": 1,
        "agent": {"preset": "ppo-default"},
        "env": {"id": DISCRETE_ID},
        "search_space_fn": "sample_ppo_params",
    }
    with pytest.raises(SpecError, match=r"env\.id"):
        parse_spec(spec)
    with pytest.raises(SpecError, match="search_space_fn"):
        parse_spec({**spec, "env": {}, "search_space_fn": "sample_sac_params"})


def test_ppo_trains_on_our_vector_env_by_default():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from agents.sb3_agents import EpisodeRecorder, episode_callback, make_model
    from agents.sb3_vec import LanderVecEnv

    env = make_config("nominal")
    config = SMALL_PPO.replace(n_envs=4)
    assert config.vec_env == "lander"  # the default
    model = make_model("ppo", config, env, 1)
    assert type(model.get_env()) is LanderVecEnv and model.n_envs == 4
    assert model.get_env().num_envs == 4
    recorder = EpisodeRecorder(1, 8)
    model.learn(total_timesteps=8 * env.max_steps, callback=episode_callback(recorder))
    assert len(recorder.rows) >= 8 and set(recorder.envs) == {0, 1, 2, 3}
    assert [r["episode"] for r in recorder.rows[:8]] == list(range(1, 9))
    sb3 = make_model("ppo", SMALL_PPO.replace(n_envs=2, vec_env="sb3"), env, 1)
    assert type(sb3.get_env()) is DummyVecEnv and sb3.n_envs == 2
    result = train_sb3("ppo", config, env, [1], 6)
    assert list(result.episodes["episode"]) == [1, 2, 3, 4, 5, 6]
    assert type(result.models[0].get_env()) is LanderVecEnv
    vec = LanderVecEnv(env, [0, 1])
    assert vec.reset().shape == (2, 5)
    with pytest.raises(AgentConfigError, match="vec_env"):
        SMALL_PPO.replace(vec_env="ray")


def test_lander_vec_env_answers_per_index_and_refuses_part_of_its_envs() -> None:
    """SB3's VecEnv methods take ``indices``: one answer per index, and since the envs are
    one program, a call for only some of them is refused rather than applied to all."""
    import pytest

    from agents.sb3_vec import LanderVecEnv
    from lander.config import make_config

    venv = LanderVecEnv(make_config("nominal"), seeds=[0, 1, 2])
    assert venv.env_method("__sizeof__", indices=[0, 1, 2]) == [venv.venv.__sizeof__()] * 3
    assert len(venv.env_method("__sizeof__")) == 3
    venv.set_attr("marker", 7)
    assert venv.get_attr("marker", indices=[1]) == [7]
    with pytest.raises(ValueError, match=r"indices=\[1\] names some of the 3 envs"):
        venv.set_attr("marker", 8, indices=[1])
    with pytest.raises(ValueError, match="env_method"):
        venv.env_method("__sizeof__", indices=0)
    assert venv.get_attr("marker") == [7, 7, 7]
