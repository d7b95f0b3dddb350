"""Dynamics against closed forms and the textbook RK4."""

import numpy as np
import pytest

from lander.config import EnvConfig
from lander.dynamics import (
    interpolate_knots,
    n_disturbance_knots,
    rk4_reference,
    sample_disturbance,
    step_dynamics,
)

G = np.array([0.0, 0.0, -3.7114])
ALPHA = 1.0 / (210.0 * 9.81)


def _fly(r, v, m, thrust, steps, disturbance=None):
    r, v, m = np.array([r], float), np.array([v], float), np.array([m], float)
    thrust = np.array([thrust], float)
    d = np.zeros((1, 3)) if disturbance is None else np.array([disturbance], float)
    for _ in range(steps):
        r, v, m = step_dynamics(r, v, m, thrust, d, G, ALPHA, 0.2, 4)
    return r[0], v[0], m[0]


def test_free_fall_matches_closed_form():
    r0, v0 = np.array([100.0, -50.0, 2000.0]), np.array([-10.0, 5.0, -80.0])
    r, v, m = _fly(r0, v0, 1950.0, [0.0, 0.0, 0.0], 100)
    t = 100 * 0.2
    np.testing.assert_allclose(v, v0 + G * t, rtol=0, atol=1e-10)
    np.testing.assert_allclose(r, r0 + v0 * t + 0.5 * G * t * t, rtol=0, atol=1e-9)
    assert m == 1950.0


def test_constant_thrust_matches_rocket_equation():
    r0, v0, m0 = np.array([0.0, 0.0, 2400.0]), np.array([-20.0, 10.0, -80.0]), 2000.0
    thrust = np.array([3000.0, -2000.0, 11000.0])
    r, v, m = _fly(r0, v0, m0, thrust, 250)
    t = 250 * 0.2
    k = ALPHA * np.linalg.norm(thrust)  # mass flow, kg/s
    m_t = m0 - k * t
    assert m == pytest.approx(m_t, rel=1e-13)  # mass is linear in time
    v_t = v0 + G * t + thrust / k * np.log(m0 / m_t)  # Tsiolkovsky with gravity
    r_t = r0 + v0 * t + 0.5 * G * t * t + thrust / k**2 * ((m0 - m_t) - m_t * np.log(m0 / m_t))
    np.testing.assert_allclose(v, v_t, rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(r, r_t, rtol=1e-10, atol=1e-8)


def test_closed_form_rk4_equals_textbook_rk4():
    rng = np.random.default_rng(1)
    b = 64
    r = rng.normal(size=(b, 3)) * 1000
    v = rng.normal(size=(b, 3)) * 50
    m = rng.uniform(1500, 2100, b)
    thrust = rng.uniform(-12000, 12000, (b, 3))
    d = rng.normal(0, 100, (b, 3))
    for substeps in (1, 4, 7):
        fast = step_dynamics(r, v, m, thrust, d, G, ALPHA, 0.2, substeps)
        slow = rk4_reference(r, v, m, thrust, d, G, ALPHA, 0.2, substeps)
        for a, b_ in zip(fast, slow, strict=True):
            np.testing.assert_allclose(a, b_, rtol=1e-13, atol=1e-11)


def test_disturbance_is_linear_between_one_second_samples():
    knots = np.array([[0.0, 10.0, -5.0], [100.0, 0.0, 5.0], [-100.0, 20.0, 5.0]])
    t = np.array([0.0, 0.2, 0.5, 1.0, 1.4, 2.0])
    got = interpolate_knots(knots, t, 1.0)
    np.testing.assert_allclose(got[1], 0.8 * knots[0] + 0.2 * knots[1])
    np.testing.assert_allclose(got[2], 0.5 * knots[0] + 0.5 * knots[1])
    np.testing.assert_allclose(got[3], knots[1])
    np.testing.assert_allclose(got[4], 0.6 * knots[1] + 0.4 * knots[2])
    np.testing.assert_allclose(got[5], knots[2])


def test_sampled_disturbance_series_interpolates_its_knots():
    config = EnvConfig(disturbance_mean_n=(-500.0, 0.0, 50.0), disturbance_std_n=100.0)
    series = sample_disturbance(np.random.default_rng(3), config)
    knots = np.random.default_rng(3).normal(
        config.disturbance_mean_n, config.disturbance_std_n, (n_disturbance_knots(config), 3)
    )
    assert series.shape == (config.max_steps, 3)
    np.testing.assert_allclose(series[0::5], knots[: config.max_steps // 5])  # every 1 s
    np.testing.assert_allclose(series[2], 0.6 * knots[0] + 0.4 * knots[1])
    # Each 1 s segment is a straight line: second differences vanish inside it.
    seg = series[5:11]
    np.testing.assert_allclose(np.diff(seg, 2, axis=0), 0.0, atol=1e-9)
    assert abs(series[:, 0].mean() + 500.0) < 30.0


def test_no_disturbance_draws_no_random_numbers():
    rng = np.random.default_rng(0)
    series = sample_disturbance(rng, EnvConfig())
    assert not series.any()
    assert rng.random() == np.random.default_rng(0).random()
