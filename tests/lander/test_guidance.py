"""Convex guidance: constraints at every node, closed forms, rollouts, demonstrations."""

import math

import numpy as np
import pytest

from lander.config import make_config
from lander.demo_file import DemoFileError, load_demonstrations, save_demonstrations
from lander.guidance import GuidanceConfig, solve_min_fuel
from lander.guidance.demos import (
    DemoRecord,
    demo_initial_conditions,
    heuristic_action,
    make_demonstration,
    make_demonstrations,
    rollout_continuous,
)
from lander.guidance.search import problem_for
from lander.guidance.terminal import open_loop_baseline, terminal_descent

R0, V0, M0 = np.array([2000.0, -1000.0, 2400.0]), np.array([-10.0, 30.0, -70.0]), 2000.0
ENV = make_config("demonstrations")
TOL = 1e-5  # relative to the scaled problem's unit sizes


@pytest.fixture(scope="module")
def thesis_traj():
    return solve_min_fuel(R0, V0, M0)


def test_every_constraint_holds_at_every_node(thesis_traj):
    t, c = thesis_traj, GuidanceConfig()
    assert t.ok and 20.0 <= t.t_f <= 100.0
    n = len(t.thrust)
    dt = t.t_f / n
    g = np.array(c.gravity_mps2)
    np.testing.assert_allclose(t.position[0], R0, atol=1e-6)
    np.testing.assert_allclose(t.velocity[0], V0, atol=1e-6)
    np.testing.assert_allclose(t.position[-1], 0.0, atol=1e-3)
    np.testing.assert_allclose(t.velocity[-1], 0.0, atol=1e-4)
    np.testing.assert_allclose(t.position[1:], t.position[:-1] + dt * t.velocity[:-1], atol=1e-3)
    np.testing.assert_allclose(
        t.velocity[1:], t.velocity[:-1] + dt * (g + t.acceleration), atol=1e-4
    )
    thrust_norm = np.linalg.norm(t.thrust, axis=1)
    assert np.all(thrust_norm <= c.rho2_n * (1 + TOL))  # ||F|| <= rho2
    assert np.all(t.thrust[:, 2] <= c.tz_max_n * (1 + TOL))  # vertical limit
    assert np.all(t.thrust[:, 2] >= -1e-3)  # pointing: phi = 90 deg
    cot = 1 / math.tan(math.radians(30.0))
    horiz = np.linalg.norm(t.position[:, :2], axis=1)
    assert np.all(horiz <= t.position[:, 2] * cot + 1e-2)  # glideslope cone
    assert np.all(np.diff(t.mass) <= 1e-9)


def test_thesis_form_fuel_equals_its_closed_form(thesis_traj):
    c = GuidanceConfig()
    g = -c.gravity_mps2[2]
    closed = M0 * (
        1 - math.exp(-c.alpha_t * c.rho2_n * (abs(V0[2]) + g * thesis_traj.t_f) / c.tz_max_n)
    )
    assert thesis_traj.fuel_kg == pytest.approx(closed, rel=1e-6)


def test_constraint_forms_order_the_fuel(thesis_traj):
    off = solve_min_fuel(R0, V0, M0, GuidanceConfig(tz_constraint="off"))
    lossless = solve_min_fuel(R0, V0, M0, GuidanceConfig(tz_constraint="lossless"))
    assert off.ok and lossless.ok
    assert off.fuel_kg < lossless.fuel_kg < thesis_traj.fuel_kg
    assert np.all(lossless.thrust[:, 2] <= 12_000.0 * (1 + 1e-4))


def test_rolled_out_thrust_lands_close_to_the_target(thesis_traj):
    # Euler (Eq. 5.36) drops the dt^2/2 a term: the flight misses by about dt/2 times the
    # velocity change; the exact zero-order-hold form leaves only the mass change within a
    # step (and the optimiser's tolerance).
    r, v, fuel = rollout_continuous(thesis_traj, ENV)
    dt = thesis_traj.t_f / len(thesis_traj.thrust)
    assert np.linalg.norm(r) <= 0.5 * dt * (np.linalg.norm(V0) + 3.7114 * thesis_traj.t_f) + 5
    assert np.linalg.norm(v) < 0.5
    assert 0 < fuel < thesis_traj.fuel_kg  # sigma > ||u|| in the thesis form: it overstates
    exact = solve_min_fuel(R0, V0, M0, GuidanceConfig(discretisation="exact"))
    r2, v2, _ = rollout_continuous(exact, ENV)
    assert np.linalg.norm(r2) < 10.0 and np.linalg.norm(v2) < 0.5


@pytest.mark.parametrize(
    ("position", "velocity"),
    [
        ([3000.0, 0.0, 100.0], [0.0, 0.0, -20.0]),  # outside the 30 deg cone
        ([0.0, 0.0, 300.0], [0.0, 0.0, -150.0]),
    ],  # too fast to stop
)
def test_infeasible_states_are_reported(position, velocity):
    result = solve_min_fuel(position, velocity, M0)
    assert result.status == "infeasible" and not result.ok
    assert "no feasible t_f" in result.message


def test_bad_guidance_input():
    assert solve_min_fuel([0, 0], [0, 0, 0], M0).status == "invalid"
    with pytest.raises(ValueError, match="tz_constraint"):
        GuidanceConfig(tz_constraint="soft")  # type: ignore[arg-type]


def test_search_and_demonstration_settings_share_the_compiled_problem():
    base = problem_for(GuidanceConfig())
    same = GuidanceConfig(t_f_slack_s=2.0, hindsight_horizon="touchdown", coarse_points=5)
    assert problem_for(same) is base
    assert problem_for(GuidanceConfig(n_nodes=50)) is not base


def test_heuristic_action_eq_5_6():
    levels = (np.array([-10.0, 0.0, 10.0]),) * 2 + (np.array([0.0, 6.0, 12.0]),)
    n = (3, 3, 3)
    # x: 4 -> a_bar 0.7 -> floor(1.4) = 1, dv > 0 -> level 2; y: -4 -> floor(0.6) = 0,
    # dv < 0 -> level 0; z: 11 -> floor(1.83) = 1, dv > 0 -> level 2.
    a = heuristic_action(np.array([4.0, -4.0, 11.0]), np.array([1.0, -1.0, 0.5]), levels, n)
    assert a == 2 * 9 + 0 * 3 + 2
    top = heuristic_action(np.array([10.0, 10.0, 12.0]), np.array([1.0, 1.0, 1.0]), levels, n)
    assert top == 26  # clipped at the top level


def test_adjusted_demonstration_ends_at_the_target():
    for r0, v0 in demo_initial_conditions()[::11]:
        rec = make_demonstration(r0, v0, ENV, GuidanceConfig())
        assert isinstance(rec, DemoRecord), rec
        t = rec.terminal
        assert t["landed"] and t["xy_position_m"] < 1e-6
        assert math.hypot(t["xy_velocity_mps"], t["z_velocity_mps"]) < 1e-6
        assert rec.velocity_error_mps > 0.1  # the heuristic alone does not land exactly
        tr = rec.transitions
        assert tr["terminated"][-1] and not tr["terminated"][:-1].any()
        np.testing.assert_array_equal(tr["obs"][1:], tr["next_obs"][:-1])


def test_thirty_three_initial_conditions():
    ics = demo_initial_conditions()
    assert len(ics) == 33
    assert {tuple(r) for r, _ in ics[:32]} == {
        (x, y, 2400.0) for x in (1000.0, 2000.0) for y in (-1000.0, 1000.0)
    }
    assert tuple(ics[32][1]) == (-40.0, 0.0, -80.0)


def test_demonstration_file_round_trip_and_rejection(tmp_path):
    raw = make_config("demonstrations", observation="raw")
    demos, stats, _ = make_demonstrations("raw", env_config=raw)
    assert (stats["status"] == "optimal").all() and len(stats) == 33
    path = save_demonstrations(tmp_path / "d.npz", demos, raw, extra={"guidance": {"n": 1}})
    back = load_demonstrations(path)
    np.testing.assert_array_equal(back.obs, demos.obs)
    np.testing.assert_array_equal(back.action, demos.action)
    assert back.metadata["guidance"] == {"n": 1}
    back.check_compatible(raw)
    with pytest.raises(DemoFileError, match="observations"):
        back.check_compatible(make_config("demonstrations"))
    with pytest.raises(DemoFileError, match="action table"):
        back.check_compatible(make_config("nominal", observation="raw"))


def test_terminal_descent_and_open_loop_baseline():
    env = make_config("disturbed", handover_altitude_m=10.0)
    landing = terminal_descent(
        np.array([3.0, 4.0, 9.0]),
        np.array([0.4, -0.2, -2.5]),
        1700.0,
        env,
        rng=np.random.default_rng(1),
    )
    assert landing["status"] == "optimal"
    assert abs(landing["xy_position_m"] - 5.0) < 1.0  # the target is the agent's own xy
    assert landing["z_velocity_mps"] < 1.0 and landing["fuel_kg"] > 0
    fast = terminal_descent(np.array([0.0, 0.0, 9.0]), np.array([0.0, 0.0, -40.0]), 1700.0, env)
    assert fast["status"] == "infeasible" and not fast["success"]
    base = open_loop_baseline(3, make_config("disturbed"), seed=2)
    assert len(base) == 3 and (base["status"] == "optimal").all()
    assert (base["xy_position_m"] < 50).all()


def test_terminal_descent_lands_only_when_it_reaches_the_ground():
    # The plan ends at r_z = 0 with v = 0; a constant vertical force it does not know about
    # moves the open-loop flight below the ground (touchdown, like the env: the flight
    # stops there) or leaves the lander above the ground when the plan ends (not landed).
    # The commanded thrust does not depend on the disturbance, so the whole plan burns the
    # same fuel either way: stopping at touchdown burns less.
    def land(push_z_n: float) -> dict:
        env = make_config(
            "disturbed",
            handover_altitude_m=10.0,
            disturbance_mean_n=(0.0, 0.0, push_z_n),
            disturbance_std_n=(0.0, 0.0, 0.0),
        )
        return terminal_descent(np.array([1.0, 2.0, 9.0]), np.array([0.3, -0.2, -2.0]), 1700.0, env)

    down, up = land(-80.0), land(80.0)
    assert down["status"] == up["status"] == "optimal"
    assert down["landed"] is True and down["success"] is True
    assert up["landed"] is False and up["success"] is False
    assert down["fuel_kg"] < up["fuel_kg"]
