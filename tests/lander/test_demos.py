"""Demonstrations: how long the heuristic flies (Eq. 5.8-5.9), the t_f slack, the tables.

Three of the 33 initial conditions keep it fast: IC 2 and the centre (IC 32), whose
heuristic flight touches down before t_f, and IC 20, whose flight to touchdown sinks for
about 28 s past t_f.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import pytest

from lander.actions import axis_levels
from lander.config import make_config
from lander.dynamics import step_dynamics
from lander.env import PoweredDescentEnv
from lander.guidance import GuidanceConfig, solve_min_fuel
from lander.guidance.demos import (
    MASS0_KG,
    DemoRecord,
    demo_initial_conditions,
    heuristic_action,
    make_demonstration,
    make_demonstrations,
    statistics_tables,
)
from tests.cli.helpers import run_main, tree_state

ENV = make_config("demonstrations")
DT_S = 0.2  # the environment's control interval (§4.2)
ICS = (2, 20, 32)
#: The flight to touchdown as the code made it before the t_f horizon existed: the
#: discretised fuel, velocity error and minimum glideslope of `lander demos` per IC.
BEFORE = {
    2: (242.71809788007613, 12.252626516459548, 27.325264177185648),
    20: (418.57558241712763, 1.3912316977718329, 28.82921436407318),
    32: (222.249492772213, 13.534053628923605, 27.000158611306425),
}


def _guidance(**kw: object) -> GuidanceConfig:
    return GuidanceConfig(gs_lim_deg=ENV.gs_lim_deg, tz_max_n=ENV.tz_max_n, **kw)  # type: ignore[arg-type]


def _demo(ic: int, **kw: object) -> DemoRecord:
    r0, v0 = demo_initial_conditions()[ic]
    rec = make_demonstration(r0, v0, ENV, _guidance(**kw))
    assert isinstance(rec, DemoRecord), rec
    return rec


@pytest.fixture(scope="module")
def default() -> dict[int, DemoRecord]:
    return {ic: _demo(ic) for ic in ICS}


@pytest.fixture(scope="module")
def touchdown() -> dict[int, DemoRecord]:
    return {ic: _demo(ic, hindsight_horizon="touchdown") for ic in ICS}


def _fly_dynamics(actions: np.ndarray, r0: np.ndarray, v0: np.ndarray) -> tuple:
    """The env's dynamics for a fixed action sequence, no ground: final r and v."""
    states = _states(actions, r0, v0)
    return states[-1]


def _states(actions: np.ndarray, r0: np.ndarray, v0: np.ndarray) -> list:
    """(r, v) before each action and after the last one, env dynamics, no ground."""
    table = PoweredDescentEnv(config=ENV).actions.thrust_n
    r, v, m = r0[None].astype(float), v0[None].astype(float), np.array([MASS0_KG])
    g = np.asarray(ENV.gravity_mps2)
    out = [(r[0], v[0])]
    for a in actions:
        r, v, m = step_dynamics(r, v, m, table[[a]], np.zeros((1, 3)), g, ENV.alpha_t, DT_S, 4)
        out.append((r[0], v[0]))
    return out


def _replay(actions: np.ndarray, r0: np.ndarray, v0: np.ndarray) -> dict[str, list]:
    """Step a fresh env through ``actions`` from (r0, v0), stopping when it ends."""
    env = PoweredDescentEnv(config=ENV)
    obs, _ = env.reset(
        seed=0, options={"initial_state": {"position": r0, "velocity": v0, "mass": MASS0_KG}}
    )
    out: dict[str, list] = {"obs": [], "reward": [], "next_obs": [], "done": [], "position": [r0]}
    for a in actions:
        nxt, reward, terminated, truncated, info = env.step(int(a))
        for key, value in zip(
            out, (obs, reward, nxt, terminated or truncated, info["position"]), strict=True
        ):
            out[key].append(value)
        obs = nxt
        if terminated or truncated:
            break
    return out


def test_default_flies_the_heuristic_exactly_round_t_f_over_dt_steps(default):
    assert ENV.dt_s == DT_S and ENV.substeps == 4
    for ic, rec in default.items():
        n = round(rec.trajectory.t_f / DT_S)
        assert len(rec.heuristic_actions) == n, ic
        # The errors of Eq. 5.8-5.9 are the state at t_f of that flight.
        r_end, v_end = _fly_dynamics(
            rec.heuristic_actions, rec.initial_position, rec.initial_velocity
        )
        assert np.linalg.norm(v_end) == pytest.approx(rec.velocity_error_mps, rel=1e-9)
        assert np.linalg.norm(r_end) == pytest.approx(rec.heuristic_position_error_m, rel=1e-9)


def test_the_heuristic_is_closed_loop_on_the_flown_velocity(default):
    levels = axis_levels(ENV)
    for ic, rec in default.items():
        traj, actions = rec.trajectory, rec.heuristic_actions
        states = _states(actions, rec.initial_position, rec.initial_velocity)
        for k, (a, (_, v)) in enumerate(zip(actions, states, strict=False)):
            t = np.array([k * DT_S])
            dv = traj.velocity_at(t + DT_S)[0] - v  # Eq. 5.7 on the flown state
            assert a == heuristic_action(traj.thrust_at(t)[0], dv, levels, ENV.n_levels), (ic, k)


def test_touchdown_option_reproduces_the_flight_to_touchdown(touchdown):
    for ic, rec in touchdown.items():
        run = _replay(rec.heuristic_actions, rec.initial_position, rec.initial_velocity)
        assert len(run["done"]) == len(rec.heuristic_actions), ic  # not cut short
        assert run["done"][-1] and not any(run["done"][:-1]), ic  # ends on its last action
        fuel, v_err, gs = BEFORE[ic]
        assert rec.terminal["fuel_kg"] == pytest.approx(fuel, rel=1e-9), ic
        assert rec.velocity_error_mps == pytest.approx(v_err, rel=1e-9), ic
        # BEFORE holds the glideslope over every state, as it was taken then.
        assert rec.terminal["min_glideslope_all_deg"] == pytest.approx(gs, rel=1e-9), ic
    assert len(touchdown[20].heuristic_actions) > round(touchdown[20].trajectory.t_f / DT_S) + 100
    assert len(touchdown[2].heuristic_actions) < round(touchdown[2].trajectory.t_f / DT_S)


def test_default_rollout_ends_at_the_target_with_the_env_transitions(default):
    for ic, rec in default.items():
        t = rec.terminal
        assert t["landed"] and t["xy_position_m"] < 1e-6, ic
        assert math.hypot(t["xy_velocity_mps"], t["z_velocity_mps"]) < 1e-6, ic
        tr = rec.transitions
        run = _replay(tr["action"], rec.adjusted_position, rec.adjusted_velocity)
        assert len(run["done"]) == len(tr["action"]) and run["done"][-1], ic
        np.testing.assert_array_equal(np.asarray(run["obs"]), tr["obs"])
        np.testing.assert_array_equal(np.asarray(run["next_obs"]), tr["next_obs"])
        np.testing.assert_array_equal(np.asarray(run["reward"]), tr["reward"])
        np.testing.assert_array_equal(np.asarray(run["done"]), tr["terminated"])


def test_glideslope_with_and_without_the_last_state_before_touchdown(default):
    for ic, rec in default.items():
        tr = rec.transitions
        run = _replay(tr["action"], rec.adjusted_position, rec.adjusted_velocity)
        states = np.asarray(run["position"])[:-1]  # t = 0 .. T-1; the last is below ground
        angle = np.degrees(np.arctan2(states[:, 2], np.hypot(states[:, 0], states[:, 1])))
        assert 0 < states[-1, 2] < 1.0, ic  # the last state before touchdown: just above
        assert rec.terminal["min_glideslope_all_deg"] == pytest.approx(angle.min(), abs=1e-9)
        assert rec.min_glideslope_before_last_deg == pytest.approx(angle[:-1].min(), abs=1e-9)
        # The success test's reading: the states at or above the env's 15 m floor.
        high = angle[states[:, 2] >= ENV.gs_floor_m]
        assert ENV.gs_floor_m == 15.0 and len(high) < len(angle)
        assert rec.terminal["min_glideslope_deg"] == pytest.approx(high.min(), abs=1e-9)


def test_t_f_slack_lengthens_the_time_of_flight_by_the_slack():
    r0, v0 = demo_initial_conditions()[32]
    base = solve_min_fuel(r0, v0, MASS0_KG, _guidance())
    slack = solve_min_fuel(r0, v0, MASS0_KG, _guidance(t_f_slack_s=2.0))
    assert base.ok and slack.ok
    assert slack.t_f == pytest.approx(base.t_f + 2.0, abs=1e-9)
    assert slack.t[-1] == pytest.approx(base.t_f + 2.0, abs=1e-9)
    # Eq. 5.26's form has a closed-form fuel in t_f: the slack solve is the one at t_f + 2.
    c = GuidanceConfig()
    closed = MASS0_KG * (
        1 - math.exp(-c.alpha_t * c.rho2_n * (abs(v0[2]) + 3.7114 * slack.t_f) / c.tz_max_n)
    )
    assert slack.fuel_kg == pytest.approx(closed, rel=1e-6) and slack.fuel_kg > base.fuel_kg
    rec = make_demonstration(r0, v0, ENV, _guidance(t_f_slack_s=2.0))
    assert isinstance(rec, DemoRecord)
    assert len(rec.heuristic_actions) == round((base.t_f + 2.0) / DT_S)


def test_a_slack_past_burn_out_is_reported_not_raised():
    r0, v0 = demo_initial_conditions()[32]
    result = solve_min_fuel(r0, v0, MASS0_KG, _guidance(t_f_slack_s=500.0))
    assert not result.ok and "t_f_slack_s" in result.message


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"t_f_slack_s": -1.0}, "t_f_slack_s = -1.0"),
        ({"t_f_slack_s": math.nan}, "t_f_slack_s = nan"),
        ({"t_f_slack_s": math.inf}, "t_f_slack_s = inf"),
        ({"t_f_slack_s": "2"}, "t_f_slack_s = '2'"),
        ({"hindsight_horizon": "end"}, "hindsight_horizon = 'end'"),
        ({"n_node": 50}, "unknown guidance field(s) ['n_node']"),
        ({"rho1_n": 20_000.0}, "rho1_n = 20000.0"),
    ],
)
def test_bad_guidance_values_are_one_line_errors(kwargs, fragment):
    with pytest.raises(ValueError) as info:
        GuidanceConfig(**kwargs)
    message = str(info.value)
    assert fragment in message and "allowed" in message and "\n" not in message


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["--t-f-slack", "-1"], "argument --t-f-slack: -1 is not allowed"),
        (["--t-f-slack", "nan"], "argument --t-f-slack: nan is not allowed"),
        (["--t-f-slack", "two"], "argument --t-f-slack: 'two' is not a number"),
        (["--hindsight-horizon", "end"], "argument --hindsight-horizon: invalid choice"),
    ],
)
def test_bad_demos_options_exit_2_with_one_line(argv, fragment, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    before = tree_state(tmp_path)
    out = run_main(["demos", "--out", "d.npz", *argv], capsys)
    assert out.code == 2
    assert len(out.error_lines) == 1 and fragment in out.error_lines[0], out.err
    assert "Traceback" not in out.err
    assert tree_state(tmp_path) == before


def test_statistics_tables_count_the_glideslope_with_and_without_the_last_state():
    rows = []
    for i, (gs, gs_before_last) in enumerate([(25.0, 31.0), (20.0, 29.0), (35.0, 35.0)]):
        rows.append(
            {
                "ic": i,
                "status": "optimal",
                "t_f_s": 40.0,
                "fuel_optimiser_kg": 330.0,
                "fuel_rolled_out_kg": 270.0,
                "min_glideslope_opt_deg": 40.0,
                "position_error_m": 60.0,
                "heuristic_position_error_m": 30.0,
                "velocity_error_mps": 1.0,
                "fuel_discrete_kg": 280.0 + 10 * i,
                "min_glideslope_discrete_deg": gs,
                "min_glideslope_before_last_deg": gs_before_last,
                "heuristic_steps": 200,
                "success": gs >= 30,
            }
        )
    text = statistics_tables(pd.DataFrame(rows), _guidance(t_f_slack_s=2.0))
    assert "glideslope below 30 deg: 2 of 3 (1 without the last state before touchdown" in text
    assert "| fuel (kg) | 290.00 | 280.00 | 300.00 | 8.16 |" in text
    assert "fuel 286 / 240.3 / 335.8 / 27.1 kg" in text  # the thesis's beside ours
    assert "heuristic flown to t_f, t_f slack 2 s" in text


def test_settings_under_which_every_optimisation_fails_are_a_one_line_error():
    """A t_f slack far past the horizon fails every solve: the error names the setting."""
    with pytest.raises(ValueError) as info:
        make_demonstrations("shaped", GuidanceConfig(t_f_slack_s=200.0))
    message = str(info.value)
    assert "t_f_slack_s = 200 s" in message and "allowed" in message and "\n" not in message
