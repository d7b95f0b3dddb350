"""Configuration defaults, presets and validation errors."""

import math

import pytest

from lander.config import SCENARIOS, TMAX_XY_CH5_N, ConfigError, EnvConfig, make_config


def test_defaults_match_the_spec():
    c = EnvConfig()
    assert c.gravity_mps2 == (0.0, 0.0, -3.7114)
    assert c.alpha_t == pytest.approx(1 / (210 * 9.81))
    assert (c.dt_s, c.substeps, c.max_steps) == (0.2, 4, 500)
    assert (c.alpha, c.beta, c.eta, c.kappa) == (-0.01, -0.05, 0.01, 10.0)
    assert (c.r_lim_m, c.v_lim_mps, c.tau1_s, c.tau2_s) == (5.0, 2.0, 20.0, 100.0)
    assert (c.tmax_xy_n, c.tz_max_n, c.tz_mid) == (5000.0, 12000.0, 6000.0)
    assert c.max_thrust_norm_n == pytest.approx(math.sqrt(2 * 5000**2 + 12000**2))
    assert c.n_actions == 27


def test_presets():
    assert set(SCENARIOS) == {"nominal", "demonstrations", "disturbed", "changed", "appendix-a"}
    nominal = make_config("nominal")
    assert nominal.gs_lim_deg == 0 and nominal.tmax_xy_n == 5000 and not nominal.disturbed
    demo = make_config("demonstrations")
    assert demo.gs_lim_deg == 30 and demo.tmax_xy_n == pytest.approx(10598.1, abs=0.1)
    assert pytest.approx(math.sqrt((19200**2 - 12000**2) / 2)) == TMAX_XY_CH5_N
    dist = make_config("disturbed")
    assert dist.disturbance_std_n == (100.0,) * 3 and dist.disturbance_mean_n == (0.0,) * 3
    changed = make_config("changed")
    assert changed.disturbance_mean_n == (-500.0,) * 3
    assert changed.init_distribution == "normal"
    assert changed.init_position_mean_m == (1800.0, -900.0, 2390.0)
    assert changed.init_velocity_std_mps == (1.67,) * 3


def test_every_field_of_a_preset_can_be_overridden():
    c = make_config("changed", tmax_xy_n=11000.0, disturbance_mean_n=(-100, 0, 0), kappa=5)
    assert c.tmax_xy_n == 11000.0 and c.disturbance_mean_n == (-100.0, 0.0, 0.0)
    assert c.kappa == 5 and c.gs_lim_deg == 30
    assert EnvConfig.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("dt_s", 0.0),
        ("dt_s", float("nan")),
        ("n_levels", (3, 1, 3)),
        ("n_levels", (3, 3)),
        ("tz_mid_n", 13000.0),
        ("gs_lim_deg", 95.0),
        ("observation", "pixels"),
        ("init_distribution", "beta"),
        ("max_steps", 0),
        ("disturbance_std_n", -1.0),
        ("init_position_low_m", (3000.0, 0.0, 0.0)),
        ("handover_altitude_m", -5.0),
        ("tau1_s", 0.0),
        ("gravity_mps2", (0.0, 0.0)),
        ("max_steps", 100_000),
    ],
)
def test_invalid_values_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        EnvConfig(**{field: value})


def test_unknown_fields_and_scenarios():
    with pytest.raises(ConfigError, match="tmax_xy"):
        make_config("nominal", tmax_x=1.0)
    with pytest.raises(ConfigError, match="allowed"):
        make_config("moon")


def test_a_stored_environment_keeps_the_definitions_it_was_made_with():
    from lander.config import make_config, stored_env

    today = make_config("appendix-a")
    assert today.gs_floor_m == 15.0 and today.target_velocity_bounds_m is not None
    # Written before the fields existed: every state counts, the polynomial is unbounded.
    old = {
        k: v
        for k, v in today.to_dict().items()
        if k not in ("gs_floor_m", "target_velocity_bounds_m")
    }
    read = stored_env(old)
    assert read.gs_floor_m == 0.0 and read.target_velocity_bounds_m is None
    # Written since: as written; an experiment of an earlier scheme keeps its own.
    assert stored_env(today.to_dict()) == today
    assert stored_env(today.to_dict(), scheme=4) == today
    earlier = stored_env(today.to_dict(), scheme=3)
    assert earlier.gs_floor_m == 0.0 and earlier.target_velocity_bounds_m is None
