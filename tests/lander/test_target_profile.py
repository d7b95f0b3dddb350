"""Appendix A: the polynomial target velocity, its fit, the preset, the diagnostics."""

import numpy as np
import pandas as pd
import pytest

from lander import PoweredDescentEnv
from lander.config import TABLE_A1_COEFFS, ConfigError, EnvConfig, make_config
from lander.guidance.fit import coefficients_table, fit_target_velocity
from lander.reward import norm3, polynomial_target_velocity, target_velocity
from lander.stats import reward_hacking, terminal_table, terminal_table_markdown


def test_polynomial_profile_by_hand():
    r = np.array([[1000.0, -500.0, 2000.0]])
    got = polynomial_target_velocity(r, TABLE_A1_COEFFS)[0]
    want = [
        -3.199e-2 * 1000 - 4.688e-6 * 1000**2,
        -6.153e-2 * -500 + 1.459e-6 * 500**2 + 4.399e-8 * (-500) ** 3,
        -6.796e-2 * 2000 + 1.582e-5 * 2000**2,
    ]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    c = EnvConfig(
        target_velocity_profile="polynomial", target_velocity_coeffs=[[2.0], [0, 1.0], [1, 0, 1]]
    )
    v, _ = target_velocity(np.array([[3.0, 2.0, 2.0]]), np.zeros((1, 3)), np.array([1.0]), c)
    np.testing.assert_allclose(v[0], [6.0, 4.0, 2.0 + 8.0])


def test_the_appendix_a_target_points_home_outside_its_fit_and_is_the_fit_inside():
    c = make_config("appendix-a")
    astray = np.array([[0.0, 2000.0, 2500.0], [0.0, -2000.0, 5000.0], [-2500.0, 0.0, 1000.0]])
    inside = np.array([[1500.0, 800.0, 2000.0], [-150.0, -900.0, 5.0]])
    one = np.ones(len(astray))
    v, _ = target_velocity(astray, np.zeros_like(astray), one, c)
    assert v[0, 1] < 0 and v[1, 1] > 0  # y: back toward the pad, from either side
    assert (v[:, 2] < 0).all() and v[2, 0] > 0  # z: down, even 5 km up; x: back from -2.5 km
    # The values at the box's nearer edge (x +-2 km, y +-1 km, z 0-2.4 km).
    edge = polynomial_target_velocity(np.array([[0.0, 1000.0, 2400.0]]), TABLE_A1_COEFFS)
    np.testing.assert_allclose(v[0], edge[0], rtol=1e-12)
    # Unbounded, Eq. A.1 as written sends the strays away.
    free, _ = target_velocity(
        astray, np.zeros_like(astray), one, c.replace(target_velocity_bounds_m=None)
    )
    assert free[0, 1] > 200 and free[1, 1] < -200 and free[1, 2] > 0
    got, _ = target_velocity(inside, np.zeros_like(inside), np.ones(2), c)
    np.testing.assert_allclose(got, polynomial_target_velocity(inside, TABLE_A1_COEFFS), rtol=0)
    with pytest.raises(ConfigError, match="target_velocity_bounds_m"):
        c.replace(target_velocity_bounds_m=[[0, 1], [2, 1], [0, 1]])


def test_env_reward_uses_the_polynomial_profile():
    env = PoweredDescentEnv(scenario="appendix-a")
    env.reset(
        seed=0,
        options={
            # inside the box the fit was made on (above 2.4 km the bounded target holds)
            "initial_state": {"position": [800, 100, 2300], "velocity": [-30, 5, -80], "mass": 2000}
        },
    )
    _, reward, _, _, info = env.step(73)
    r, v = info["position"][None], info["velocity"][None]
    v_targ = polynomial_target_velocity(r, TABLE_A1_COEFFS)
    c = env.config
    want = (
        c.alpha * norm3(v - v_targ)[0]
        + c.beta * np.linalg.norm(info["thrust"]) / c.max_thrust_norm_n
        + c.eta
    )
    assert reward == pytest.approx(want, rel=1e-12)


def test_appendix_a_preset():
    c = make_config("appendix-a")
    env = PoweredDescentEnv(config=c)
    assert env.action_space.n == 147 and c.observation == "raw"
    levels = np.unique(env.actions.thrust_n[:, 0])
    np.testing.assert_allclose(levels, np.linspace(-10_000, 10_000, 7))
    assert np.unique(env.actions.thrust_n[:, 2]).tolist() == [0.0, 6500.0, 13000.0]
    assert c.disturbance_std_n == (100.0,) * 3 and c.init_position_low_m == (400.0, -1100.0, 2400.0)


def test_fit_recovers_known_coefficients():
    rng = np.random.default_rng(0)
    r = rng.uniform(-2000, 2500, size=(500, 3))
    truth = ((-0.03, 2e-6), (-0.06, 1e-6, 4e-8), (-0.07, 1.5e-5))
    v = polynomial_target_velocity(r, truth)
    fitted = fit_target_velocity(r, v, (2, 3, 2))
    for f, t in zip(fitted, truth, strict=True):
        np.testing.assert_allclose(f, t, rtol=1e-8)
    assert "Table A.1" in coefficients_table(fitted)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [({"degrees": (0, 2, 2)}, "degrees"), ({"degrees": (2, 2)}, "degrees")],
)
def test_fit_bad_input(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        fit_target_velocity(np.ones((10, 3)), np.ones((10, 3)), **kwargs)


def test_fit_needs_enough_samples():
    with pytest.raises(ConfigError, match="samples"):
        fit_target_velocity(np.ones((2, 3)), np.ones((2, 3)), (2, 3, 2))


@pytest.mark.parametrize(
    "coeffs", [[[1.0], [2.0]], [[1.0], [float("nan")], [1.0]], [[], [1.0], [1.0]], "abc"]
)
def test_bad_coefficients_name_the_field(coeffs):
    with pytest.raises(ConfigError, match="target_velocity_coeffs"):
        EnvConfig(target_velocity_coeffs=coeffs)
    with pytest.raises(ConfigError, match="target_velocity_profile"):
        EnvConfig(target_velocity_profile="spline")


def test_reward_hacking_counts():
    def ep(landed, truncated, vxy, vz):
        return {
            "xy_position_m": 1.0,
            "xy_velocity_mps": vxy,
            "z_velocity_mps": vz,
            "fuel_kg": 300.0,
            "success": False,
            "glideslope_ok": True,
            "landed": landed,
            "truncated": truncated,
        }

    episodes = [
        ep(True, False, 0.5, 1.0),
        ep(True, False, 1.5, 1.5),
        ep(False, True, 0.0, 0.1),
        ep(False, True, 0.2, 0.3),
        ep(True, False, 0.0, 9.0),
    ]
    assert reward_hacking(pd.DataFrame(episodes)) == {
        "landed": 3,
        "truncated": 2,
        "hard_landings": 2,
    }
    table = terminal_table(episodes)
    assert table.attrs["truncated"] == 2 and table.attrs["hard_landings"] == 2
    assert "3 of 5 reached r_z <= 0, 2 truncated (hovering), 2 landed at >= 2 m/s" in (
        terminal_table_markdown(episodes)
    )
