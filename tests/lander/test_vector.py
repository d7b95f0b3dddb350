"""The vectorised environment equals B single environments, number for number."""

import numpy as np
import pytest

from lander import PoweredDescentEnv, PoweredDescentVectorEnv
from lander.actions import ActionError


@pytest.mark.parametrize(
    ("scenario", "overrides", "continuous"),
    [
        ("nominal", {}, False),
        ("disturbed", {"observation": "raw"}, False),
        ("changed", {"handover_altitude_m": 10.0}, False),
        ("disturbed", {}, True),
    ],
)
def test_vector_env_equals_single_envs_exactly(scenario, overrides, continuous):
    seeds = [3, 5, 7, 11, 13]
    venv = PoweredDescentVectorEnv(
        len(seeds), scenario=scenario, continuous=continuous, **overrides
    )
    envs = [PoweredDescentEnv(scenario=scenario, continuous=continuous, **overrides) for _ in seeds]
    obs, _ = venv.reset(seed=seeds)
    singles = [e.reset(seed=s)[0] for e, s in zip(envs, seeds, strict=True)]
    np.testing.assert_array_equal(obs, np.stack(singles))
    rng = np.random.default_rng(0)
    finished = 0
    for _ in range(1200):
        if continuous:
            actions = rng.uniform(-1.2, 1.2, size=(len(seeds), 3))
        else:
            actions = rng.integers(27, size=len(seeds))
        obs, rewards, terminated, truncated, info = venv.step(actions)
        for i, env in enumerate(envs):
            o, r, te, tr, inf = env.step(actions[i] if continuous else int(actions[i]))
            assert r == rewards[i] and te == terminated[i] and tr == truncated[i]
            np.testing.assert_array_equal(info["final_obs"][i], o)
            np.testing.assert_array_equal(info["position"][i], inf["position"])
            np.testing.assert_array_equal(info["disturbance"][i], inf["disturbance"])
            if te or tr:
                finished += 1
                assert info["_terminal"][i] and info["_final_obs"][i]
                for key, value in inf["terminal"].items():
                    assert info["terminal"][key][i] == value, key
                o, _ = env.reset()
            np.testing.assert_array_equal(obs[i], o)
    assert finished >= 10


def test_a_row_does_not_depend_on_the_other_rows():
    a = PoweredDescentVectorEnv(1, scenario="disturbed")
    b = PoweredDescentVectorEnv(4, scenario="disturbed")
    oa, _ = a.reset(seed=[42])
    ob, _ = b.reset(seed=[1, 42, 2, 3])
    np.testing.assert_array_equal(oa[0], ob[1])
    rng = np.random.default_rng(5)
    for _ in range(400):
        act = rng.integers(27, size=4)
        ra = a.step(act[1:2])
        rb = b.step(act)
        np.testing.assert_array_equal(ra[0][0], rb[0][1])
        assert ra[1][0] == rb[1][1]


def test_int_seed_gives_consecutive_seeds_and_reset_mask():
    venv = PoweredDescentVectorEnv(3)
    obs, _ = venv.reset(seed=10)
    np.testing.assert_array_equal(obs[2], PoweredDescentEnv().reset(seed=12)[0])
    before = obs.copy()
    obs2, _ = venv.reset(
        seed=[None, 99, None], options={"reset_mask": np.array([False, True, False])}
    )
    np.testing.assert_array_equal(obs2[0], before[0])
    np.testing.assert_array_equal(obs2[1], PoweredDescentEnv().reset(seed=99)[0])


def test_without_autoreset_finished_envs_wait_for_reset():
    venv = PoweredDescentVectorEnv(2, autoreset=False, max_steps=3)
    venv.reset(seed=0)
    for _ in range(3):
        _, _, _, truncated, _ = venv.step(np.array([13, 13]))
    assert truncated.all()
    with pytest.raises(RuntimeError, match="reset"):
        venv.step(np.array([13, 13]))
    venv.reset(options={"reset_mask": np.array([True, True])})
    venv.step(np.array([13, 13]))


def test_initial_state_broadcast():
    venv = PoweredDescentVectorEnv(3)
    _, info = venv.reset(
        seed=0,
        options={
            "initial_state": {
                "position": [0, 0, 100.0],
                "velocity": [[0, 0, -1]] * 3,
                "mass": [1900, 2000, 2100],
            }
        },
    )
    np.testing.assert_array_equal(info["mass"], [1900, 2000, 2100])
    np.testing.assert_array_equal(info["position"][:, 2], 100.0)


@pytest.mark.parametrize(
    ("continuous", "actions", "match"),
    [
        (False, np.array([1, 2]), "shape"),
        (False, np.array([1, 2, 30]), "out of range"),
        (False, np.array([1.0, 2.0, 3.0]), "integer"),
        (True, np.zeros((3, 2)), "shape"),
        (True, np.full((3, 3), np.nan), "finite"),
    ],
)
def test_bad_batch_actions(continuous, actions, match):
    venv = PoweredDescentVectorEnv(3, continuous=continuous)
    venv.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        venv.step(actions)


def test_bad_vector_arguments():
    with pytest.raises(ValueError, match="num_envs"):
        PoweredDescentVectorEnv(0)
    venv = PoweredDescentVectorEnv(2)
    with pytest.raises(ValueError, match="seeds"):
        venv.reset(seed=[1, 2, 3])
    with pytest.raises(ValueError, match="reset_mask"):
        venv.reset(options={"reset_mask": np.array([1, 0])})


def test_gym_make_vec_builds_our_vector_env_for_both_ids() -> None:
    """Gymnasium's own constructor gives the one-program vector env, not B single envs
    in a SyncVectorEnv, with the id's arguments and the caller's."""
    import gymnasium as gym
    import numpy as np

    import lander

    made = gym.make_vec(lander.ENV_ID, 4, scenario="disturbed")
    direct = lander.PoweredDescentVectorEnv(4, scenario="disturbed")
    assert type(made) is lander.PoweredDescentVectorEnv and made.num_envs == 4
    a, _ = made.reset(seed=3)
    b, _ = direct.reset(seed=3)
    actions = np.random.default_rng(0).integers(made.actions.n, size=(20, 4))
    for act in actions:
        a, ra, *_ = made.step(act)
        b, rb, *_ = direct.step(act)
    assert np.array_equal(a, b) and np.array_equal(ra, rb)
    continuous = gym.make_vec(lander.CONTINUOUS_ENV_ID, 2)
    assert type(continuous) is lander.PoweredDescentVectorEnv and continuous.continuous
