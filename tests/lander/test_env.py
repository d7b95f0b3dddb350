"""The Gymnasium environment: contract checks, episodes, termination and info."""

import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import lander
from lander import CONTINUOUS_ENV_ID, ENV_ID, PoweredDescentEnv
from lander.actions import ActionError
from lander.config import TMAX_XY_CH5_N

HOVER_STATE = {"position": [100.0, 50.0, 2000.0], "velocity": [0.0, 0.0, 0.0], "mass": 2000.0}


@pytest.mark.parametrize("env_id", [ENV_ID, CONTINUOUS_ENV_ID])
@pytest.mark.parametrize("observation", ["shaped", "raw"])
def test_gymnasium_and_sb3_checkers(env_id, observation):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, observation=observation)
    check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(PoweredDescentEnv(observation=observation, continuous="Continuous" in env_id))


def test_spaces():
    env = PoweredDescentEnv()
    assert env.action_space.n == 27
    assert env.observation_space.shape == (5,)
    assert PoweredDescentEnv(observation="raw").observation_space.shape == (7,)
    assert PoweredDescentEnv(n_levels=(7, 7, 3)).action_space.n == 147
    cont = PoweredDescentEnv(continuous=True)
    assert cont.action_space.shape == (3,)


def test_action_table_index_order():
    env = PoweredDescentEnv(tmax_xy_n=5000.0, tz_max_n=12000.0, tz_mid_n=5000.0)
    table = env.actions.thrust_n
    for ix, tx in enumerate([-5000.0, 0.0, 5000.0]):
        for iy, ty in enumerate([-5000.0, 0.0, 5000.0]):
            for iz, tz in enumerate([0.0, 5000.0, 12000.0]):
                assert table[ix * 9 + iy * 3 + iz].tolist() == [tx, ty, tz]


def test_continuous_mapping_and_clipping():
    env = PoweredDescentEnv(continuous=True)
    np.testing.assert_allclose(env.thrust_of([1.0, -1.0, -1.0])[0], [5000.0, -5000.0, 0.0])
    np.testing.assert_allclose(env.thrust_of([0.5, 0.0, 0.0])[0], [2500.0, 0.0, 6000.0])
    np.testing.assert_allclose(env.thrust_of([3.0, -7.0, 2.0])[0], [5000.0, -5000.0, 12000.0])


def test_episode_runs_and_reports_terminal_statistics():
    env = PoweredDescentEnv(scenario="disturbed")
    _, info = env.reset(seed=4)
    assert set(info) == {"position", "velocity", "mass"}
    m0 = info["mass"]
    total = 0.0
    while True:
        _, reward, terminated, truncated, info = env.step(env.action_space.sample())
        total += reward
        assert {"position", "velocity", "mass", "thrust", "disturbance"} <= set(info)
        if terminated or truncated:
            break
        assert "terminal" not in info
    t = info["terminal"]
    r, v = info["position"], info["velocity"]
    assert t["xy_position_m"] == pytest.approx(math.hypot(r[0], r[1]))
    assert t["xy_velocity_mps"] == pytest.approx(math.hypot(v[0], v[1]))
    assert t["z_velocity_mps"] == pytest.approx(abs(v[2]))
    assert t["fuel_kg"] == pytest.approx(m0 - info["mass"])
    assert t["episode_return"] == pytest.approx(total)
    assert t["landed"] == (r[2] <= 0) and terminated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def test_truncation_after_max_steps():
    env = PoweredDescentEnv(max_steps=20)
    env.reset(seed=0, options={"initial_state": HOVER_STATE})
    for step in range(1, 21):
        _, _, terminated, truncated, info = env.step(13)
        assert not terminated
        assert truncated == (step == 20)
    assert info["terminal"]["truncated"] and not info["terminal"]["landed"]
    assert info["terminal"]["episode_steps"] == 20


def test_handover_altitude_terminates_early():
    state = {"position": [2.0, 1.0, 30.0], "velocity": [0.0, 0.0, -5.0], "mass": 2000.0}
    env = PoweredDescentEnv(handover_altitude_m=10.0)
    env.reset(seed=0, options={"initial_state": state})
    while True:
        _, _, terminated, truncated, info = env.step(0)  # no vertical thrust: falls
        if terminated or truncated:
            break
    assert terminated and 0 < info["position"][2] <= 10.0
    assert not info["terminal"]["landed"]


def test_successful_landing_gets_kappa_and_success():
    # Start just above the target, descending slowly: the next step touches down softly.
    state = {"position": [0.05, 0.05, 0.1], "velocity": [0.0, 0.0, -1.0], "mass": 2000.0}
    env = PoweredDescentEnv(scenario="demonstrations")
    env.reset(seed=0, options={"initial_state": state})
    _, reward, terminated, _, info = env.step(12)  # no lateral thrust, engine off
    assert terminated and info["terminal"]["success"] and info["terminal"]["landed"]
    assert reward > 9.0


def test_minimum_glideslope_excludes_the_final_state():
    # Fly sideways at low altitude: the glideslope angle falls every step.
    state = {"position": [10.0, 0.0, 40.0], "velocity": [30.0, 0.0, -4.0], "mass": 2000.0}
    env = PoweredDescentEnv(scenario="demonstrations")
    env.reset(seed=0, options={"initial_state": state})
    positions = [np.array(state["position"])]
    while True:
        _, _, terminated, truncated, info = env.step(13)
        positions.append(info["position"])
        if terminated or truncated:
            break
    kept = positions[:-1]
    angles = [math.degrees(math.atan2(p[2], math.hypot(p[0], p[1]))) for p in kept]
    floored = [a for a, p in zip(angles, kept, strict=True) if p[2] >= 15.0]
    assert len(floored) < len(angles)  # the flight went below the 15 m floor
    assert info["terminal"]["min_glideslope_deg"] == pytest.approx(min(floored), rel=1e-12)
    assert info["terminal"]["glideslope_ok"] == (min(floored) >= 30.0)
    assert info["terminal"]["min_glideslope_all_deg"] == pytest.approx(min(angles), rel=1e-12)
    assert info["terminal"]["glideslope_ok_all"] == (min(angles) >= 30.0)


def _land_offset(floor_m):
    """Descend from 20 m, 2 m sideways of the pad, slowly: the terminal record."""
    state = {"position": [2.0, 0.0, 20.0], "velocity": [0.0, 0.0, -1.5], "mass": 2000.0}
    env = PoweredDescentEnv(scenario="demonstrations", gs_floor_m=floor_m)
    env.reset(seed=0, options={"initial_state": state})
    mid, top = 13, 14  # no lateral thrust; the middle and the largest vertical level
    velocity_z = -1.5
    while True:
        _, _, terminated, truncated, info = env.step(top if velocity_z < -1.5 else mid)
        velocity_z = info["velocity"][2]
        if terminated or truncated:
            return info["terminal"]


def test_a_landing_2_m_off_keeps_the_glideslope_above_the_floor_only():
    # 2 m sideways: within r_lim (5 m), but under 30 deg below about 1.15 m of altitude.
    floored, every = _land_offset(15.0), _land_offset(0.0)
    assert floored["landed"] and every["landed"]
    assert floored["glideslope_ok"] and not every["glideslope_ok"]
    assert floored["min_glideslope_all_deg"] == every["min_glideslope_deg"] < 30.0
    assert floored["min_glideslope_deg"] > 80.0


def test_reset_is_reproducible_for_a_seed():
    def episode(seed):
        env = PoweredDescentEnv(scenario="disturbed")
        obs, _ = env.reset(seed=seed)
        out = [obs]
        rng = np.random.default_rng(0)
        for _ in range(50):
            obs, r, *_ = env.step(int(rng.integers(27)))
            out.append(obs)
            out.append(np.array([r]))
        return np.concatenate(out)

    np.testing.assert_array_equal(episode(7), episode(7))
    assert not np.array_equal(episode(7), episode(8))


def test_reset_from_given_state():
    env = PoweredDescentEnv(observation="raw")
    obs, info = env.reset(
        seed=1, options={"initial_state": {"position": [1, 2, 3], "velocity": [4, 5, 6], "mass": 7}}
    )
    np.testing.assert_array_equal(info["position"], [1, 2, 3])
    np.testing.assert_allclose(
        obs,
        np.array([1, 2, 3, 4, 5, 6, 7]) * np.array([0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005]),
        rtol=1e-6,
    )
    with pytest.raises(ValueError, match="missing"):
        env.reset(options={"initial_state": {"position": [0, 0, 1]}})
    with pytest.raises(ValueError, match="velocity"):
        env.reset(options={"initial_state": {**HOVER_STATE, "velocity": [0, np.nan, 0]}})


def test_changed_scenario_initial_state_distribution():
    env = PoweredDescentEnv(scenario="changed")
    starts = np.array([env.reset(seed=s)[1]["position"] for s in range(200)])
    assert np.abs(starts.mean(axis=0) - [1800, -900, 2390]).max() < 2.0
    assert 3.5 < starts.std(axis=0).mean() < 6.5
    assert env.config.tmax_xy_n == pytest.approx(TMAX_XY_CH5_N)


@pytest.mark.parametrize(
    ("action", "match"),
    [
        (27, "out of range"),
        (-1, "out of range"),
        (2.0, "integer"),
        (True, "integer"),
        ("3", "integer"),
        (np.array([1, 2]), "shape"),
    ],
)
def test_bad_discrete_actions(action, match):
    env = PoweredDescentEnv()
    env.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        env.step(action)


@pytest.mark.parametrize(
    ("action", "match"),
    [([np.nan, 0, 0], "finite"), ([np.inf, 0, 0], "finite"), ([0, 0], "shape"), ("abc", "numeric")],
)
def test_bad_continuous_actions(action, match):
    env = PoweredDescentEnv(continuous=True)
    env.reset(seed=0)
    with pytest.raises(ActionError, match=match):
        env.step(action)


def test_numpy_integer_actions_are_accepted():
    env = PoweredDescentEnv()
    env.reset(seed=0)
    env.step(np.int64(3))
    env.step(np.array(4))


def test_render_rgb_array():
    env = gym.make(ENV_ID, render_mode="rgb_array", scenario="demonstrations")
    env.reset(seed=0)
    for _ in range(5):
        env.step(13)
    image = env.render()
    assert image.ndim == 3 and image.shape[2] == 3 and image.dtype == np.uint8
    assert image.std() > 0
    assert PoweredDescentEnv().render() is None


def test_gymnasium_make_and_scenario_kwargs():
    env = gym.make(ENV_ID, scenario="disturbed", tmax_xy_n=11000.0)
    assert env.unwrapped.config.tmax_xy_n == 11000.0
    assert env.unwrapped.config.disturbance_std_n == (100.0, 100.0, 100.0)
    assert lander.make_config("nominal").gs_lim_deg == 0.0
