"""The terminal-state table (thesis Table 4.4 format)."""

import numpy as np
import pandas as pd
import pytest

from lander.rollout import random_rollout
from lander.stats import terminal_table, terminal_table_markdown


def test_table_statistics_by_hand():
    episodes = [
        {
            "xy_position_m": 1.0,
            "xy_velocity_mps": 0.5,
            "z_velocity_mps": 1.0,
            "fuel_kg": 300.0,
            "success": True,
            "glideslope_ok": True,
            "landed": True,
        },
        {
            "xy_position_m": 3.0,
            "xy_velocity_mps": 1.5,
            "z_velocity_mps": 3.0,
            "fuel_kg": 320.0,
            "success": False,
            "glideslope_ok": True,
            "landed": True,
        },
    ]
    table = terminal_table(episodes)
    assert table.loc["xy-position (m)"].tolist() == [2.0, 1.0, 3.0, 1.0]
    assert table.loc["fuel (kg)", "mean"] == 310.0
    assert table.attrs["success_rate"] == 0.5 and table.attrs["glideslope_rate"] == 1.0
    text = terminal_table_markdown(episodes)
    assert "| xy-velocity (m/s)" in text and "success rate: 50.0%" in text


def test_table_errors():
    with pytest.raises(ValueError, match="at least one"):
        terminal_table(
            pd.DataFrame(
                columns=[
                    "xy_position_m",
                    "xy_velocity_mps",
                    "z_velocity_mps",
                    "fuel_kg",
                    "success",
                    "glideslope_ok",
                ]
            )
        )
    with pytest.raises(ValueError, match="missing"):
        terminal_table([{"xy_position_m": 1.0}])


def test_random_rollout_is_deterministic():
    a = random_rollout(20, seed=3, num_envs=8)
    b = random_rollout(20, seed=3, num_envs=8)
    pd.testing.assert_frame_equal(a, b)
    assert len(a) == 20 and a["landed"].all()
    assert np.isfinite(terminal_table(a).to_numpy()).all()
