"""The one config mechanism, on the environment's config: frozen, one-line errors naming
the field and what is allowed, unknown fields refused, dict round trips, stored dicts."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pydantic
import pytest

from lander.config import (
    BEFORE_THESIS_DEFINITIONS,
    SCENARIOS,
    ConfigError,
    EnvConfig,
    make_config,
    stored_env,
)

STORED = Path(__file__).parents[1] / "data" / "configs_v11"


def test_a_config_is_frozen_and_hashable():
    c = make_config("disturbed")
    with pytest.raises(pydantic.ValidationError):
        c.dt_s = 0.1  # type: ignore[misc]
    assert hash(c) == hash(make_config("disturbed"))
    assert {c: 1}[make_config("disturbed")] == 1


@pytest.mark.parametrize(
    "make",
    [
        lambda: EnvConfig(tmax_x=1.0),
        lambda: EnvConfig.from_dict({"tmax_x": 1.0}),
        lambda: EnvConfig().replace(tmax_x=1.0),
    ],
    ids=["constructor", "from_dict", "replace"],
)
def test_unknown_fields_are_refused_everywhere_in_one_line(make):
    with pytest.raises(ConfigError) as info:
        make()
    message = str(info.value)
    assert message.startswith("unknown environment field(s) ['tmax_x']; allowed: [")
    assert "'tmax_xy_n'" in message and "\n" not in message


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"dt_s": "fast"}, "dt_s = 'fast' has the wrong type; allowed: a finite number > 0"),
        ({"dt_s": True}, "dt_s = True has the wrong type; allowed: a finite number > 0"),
        ({"substeps": 2.5}, "substeps = 2.5 has the wrong type; allowed: an integer >= 1"),
        (
            {"observation": "pixels"},
            "observation = 'pixels' is invalid; allowed: 'shaped' or 'raw'",
        ),
        (
            {"gravity_mps2": [0.0, float("inf"), -3.7]},
            "gravity_mps2 = [0.0, inf, -3.7] is invalid; allowed: three finite numbers",
        ),
        (
            {"init_mass_high_kg": 1800.0},
            "init_mass_high_kg = 1800.0 is invalid; allowed: >= init_mass_low_kg = 1900.0",
        ),
    ],
)
def test_an_error_names_the_field_its_value_and_what_is_allowed(change, expected):
    with pytest.raises(ConfigError) as info:
        EnvConfig(**change)
    assert str(info.value).startswith(expected) and "\n" not in str(info.value)


def test_round_trip_through_json():
    for scenario in SCENARIOS:
        c = make_config(scenario)
        assert EnvConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c


def test_dicts_stored_by_the_previous_version_load_to_the_same_environment():
    stored = json.loads((STORED / "envs.json").read_text())
    # Written before scheme 4: read as stored records, they keep that code's definitions.
    old = BEFORE_THESIS_DEFINITIONS
    wanted = {s: make_config(s, **old) for s in SCENARIOS}
    wanted["changed+kappa=5,tmax_xy_n=11000"] = make_config(
        "changed", kappa=5, tmax_xy_n=11000, **old
    )
    assert set(stored) == set(wanted)
    for name, data in stored.items():
        assert not set(old) & set(data)
        c = stored_env(data)
        assert c == wanted[name], name
        assert c.target_velocity_coeffs == tuple(tuple(a) for a in data["target_velocity_coeffs"])
        assert c.max_thrust_norm_n == math.sqrt(2 * data["tmax_xy_n"] ** 2 + data["tz_max_n"] ** 2)
    run = json.loads((STORED / "dqn_run.json").read_text())
    assert EnvConfig.from_dict(run["env"]).tmax_xy_n == 7000.0
