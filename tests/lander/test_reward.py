"""Target velocity, reward terms, observations and glideslope against hand computations."""

import math

import numpy as np
import pytest

from lander.config import EnvConfig
from lander.reward import (
    glideslope_deg,
    observe,
    shaped_reward,
    success_condition,
    target_velocity,
)

CONFIG = EnvConfig()


def _hand_v_targ(r, v, v0, above):
    r, v = np.asarray(r, float), np.asarray(v, float)
    if above:
        r_hat, v_hat, tau = r - [0, 0, 15], v - [0, 0, -2], 20.0
    else:
        r_hat, v_hat, tau = np.array([0, 0, r[2]]), v - [0, 0, -1], 100.0
    t_go = np.linalg.norm(r_hat) / np.linalg.norm(v_hat)
    return -v0 * r_hat / np.linalg.norm(r_hat) * (1 - math.exp(-t_go / tau)), t_go


@pytest.mark.parametrize(
    ("r", "v", "above"),
    [
        ([1200.0, -300.0, 1500.0], [-40.0, 10.0, -60.0], True),
        ([3.0, 4.0, 16.0], [-0.5, 0.2, -3.0], True),
        ([3.0, 4.0, 12.0], [-0.5, 0.2, -3.0], False),
        ([0.5, -0.5, 1.0], [0.1, 0.0, -1.5], False),
    ],
)
def test_target_velocity_above_and_below_15_m(r, v, above):
    v0 = 95.0
    got, t_go = target_velocity(np.array([r]), np.array([v]), np.array([v0]), CONFIG)
    want, want_t_go = _hand_v_targ(r, v, v0, above)
    np.testing.assert_allclose(got[0], want, rtol=1e-12)
    assert t_go[0] == pytest.approx(want_t_go, rel=1e-12)
    if not above:
        assert got[0][0] == 0.0 and got[0][1] == 0.0  # vertical below 15 m


def test_target_velocity_at_the_surface_is_finite():
    got, t_go = target_velocity(
        np.array([[0.0, 0.0, 0.0]]), np.array([[0.0, 0.0, -1.0]]), np.array([90.0]), CONFIG
    )
    assert np.all(np.isfinite(got)) and np.isfinite(t_go).all()


def test_reward_terms_by_hand():
    v = np.array([[-5.0, 2.0, -30.0]])
    v_targ = np.array([[-4.0, 1.0, -28.0]])
    thrust = np.array([5000.0, 0.0, 12000.0])
    f_max = math.sqrt(2 * 5000.0**2 + 12000.0**2)
    want = -0.01 * math.sqrt(1 + 1 + 4) - 0.05 * np.linalg.norm(thrust) / f_max + 0.01
    got = shaped_reward(v, v_targ, np.array([np.linalg.norm(thrust)]), np.array([False]), CONFIG)
    assert got[0] == pytest.approx(want, rel=1e-12)
    bonus = shaped_reward(v, v_targ, np.array([np.linalg.norm(thrust)]), np.array([True]), CONFIG)
    assert bonus[0] - got[0] == pytest.approx(10.0)


def test_coefficients_are_configurable():
    c = EnvConfig(alpha=-1.0, beta=0.0, eta=0.5, kappa=3.0, thrust_norm_n=1000.0)
    got = shaped_reward(
        np.array([[1.0, 0, 0]]), np.zeros((1, 3)), np.array([500.0]), np.array([True]), c
    )
    assert got[0] == pytest.approx(-1.0 + 0.5 + 3.0)
    c2 = EnvConfig(beta=-1.0, thrust_norm_n=1000.0)
    got2 = shaped_reward(
        np.zeros((1, 3)), np.zeros((1, 3)), np.array([500.0]), np.array([False]), c2
    )
    assert got2[0] == pytest.approx(-0.5 + 0.01)


def test_success_condition():
    c = EnvConfig(gs_lim_deg=30.0)
    r = np.array([[1.0, 1.0, -0.1], [1.0, 1.0, 0.1], [4.0, 3.0, -0.1], [1.0, 0.0, -0.1]])
    v = np.array([[0.5, 0.5, -1.0], [0.5, 0.5, -1.0], [0.5, 0.5, -1.0], [0.5, 0.5, -1.9]])
    gs = np.array([45.0, 45.0, 45.0, 29.9])
    assert success_condition(r, v, gs, c).tolist() == [True, False, False, False]
    fast = np.array([[0.0, 0.0, -2.1]])
    assert not success_condition(r[:1], fast, gs[:1], c)[0]


def test_glideslope_angle():
    r = np.array([[100.0, 0.0, 100.0], [0.0, 0.0, 50.0], [3.0, 4.0, 5.0 * math.sqrt(3)]])
    np.testing.assert_allclose(glideslope_deg(r), [45.0, 90.0, 60.0])


def test_observations():
    r, v, m = np.array([[10.0, 20.0, 300.0]]), np.array([[1.0, 2.0, -3.0]]), np.array([1950.0])
    v_targ, t_go = np.array([[0.5, 0.5, -2.0]]), np.array([12.5])
    shaped = observe(r, v, m, v_targ, t_go, CONFIG)
    np.testing.assert_allclose(shaped[0], [0.5, 1.5, -1.0, 12.5, 300.0])
    raw = observe(r, v, m, v_targ, t_go, EnvConfig(observation="raw"))
    np.testing.assert_allclose(raw[0], [0.1, 0.2, 3.0, 0.1, 0.2, -0.3, 9.75], rtol=1e-6)
    assert shaped.dtype == np.float32 and raw.dtype == np.float32
