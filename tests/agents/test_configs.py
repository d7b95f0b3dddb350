"""Every agent config through the one mechanism: unknown fields refused everywhere in one
line, errors naming the field and what is allowed, dict round trips, stored run.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from agents.config import AgentConfigError, DQNConfig
from agents.eqlm_agent import EQLMConfig
from agents.registry import kind_of
from agents.sb3_agents import PPOConfig, SB3DQNConfig
from cli.main import main
from lander.config import ConfigError

STORED = Path(__file__).parents[1] / "data" / "configs_v11"
CONFIGS = {"DQN": DQNConfig, "PPO": PPOConfig, "SB3 DQN": SB3DQNConfig, "EQLM": EQLMConfig}


@pytest.mark.parametrize("label", sorted(CONFIGS))
@pytest.mark.parametrize("how", ["constructor", "from_dict", "replace"])
def test_unknown_fields_are_one_line_errors(label, how):
    cls = CONFIGS[label]
    make = {
        "constructor": lambda: cls(unknown=1),
        "from_dict": lambda: cls.from_dict({"unknown": 1}),
        "replace": lambda: cls().replace(unknown=1),
    }[how]
    with pytest.raises(AgentConfigError) as info:
        make()
    allowed = sorted(cls.model_fields)
    assert str(info.value) == f"unknown {label} field(s) ['unknown']; allowed: {allowed}"


def test_a_kind_refuses_a_stored_dict_with_an_unknown_field():
    with pytest.raises(AgentConfigError, match=r"unknown SB3 DQN field\(s\) \['unknown'\]"):
        kind_of("sb3-dqn").config_from_dict({**SB3DQNConfig().to_dict(), "unknown": 1})


def test_lander_train_refuses_an_unknown_sb3_dqn_field(tmp_path, capsys):
    out = tmp_path / "run"
    tiny = ["--episodes", "1", "--seeds", "0", "--test-episodes", "0"]
    argv = ["train", "--preset", "sb3-dqn", "--agent", "unknown=1", "--out", str(out), *tiny]
    code = main(argv)
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert code == 2 and len(lines) == 1 and "Traceback" not in err
    assert lines[0].startswith("lander train: error: --agent: unknown SB3 DQN field(s) ['unknown']")
    assert not out.exists()


@pytest.mark.parametrize(
    ("make", "expected"),
    [
        (lambda: SB3DQNConfig(gamma=1.5), "gamma = 1.5 is invalid; allowed: a number in (0, 1]"),
        (lambda: SB3DQNConfig(hidden=[16, 0]), "hidden = [16, 0] is invalid; allowed: one or more"),
        (lambda: EQLMConfig(n_step=0), "n_step = 0 is invalid; allowed: an integer >= 1"),
        (lambda: EQLMConfig(init="ridge"), "init = 'ridge' is invalid; allowed: 'regularised' or"),
        (lambda: PPOConfig(n_steps=32), "batch_size = 64 is invalid; allowed: an integer in (1, n"),
        (lambda: DQNConfig(batch_size=0), "batch_size = 0 is invalid; allowed: an integer > 0 (0"),
        (
            lambda: DQNConfig(hidden=(16, 8.0)),
            "hidden = (16, 8.0) has the wrong type; allowed: one",
        ),
    ],
)
def test_an_error_names_the_field_and_what_is_allowed(make, expected):
    with pytest.raises(AgentConfigError) as info:
        make()
    assert str(info.value).startswith(expected) and "\n" not in str(info.value)
    assert isinstance(info.value, ConfigError)


@pytest.mark.parametrize("label", sorted(CONFIGS))
def test_round_trip_through_json(label):
    c = CONFIGS[label]()
    assert CONFIGS[label].from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert hash(c) == hash(CONFIGS[label]())


@pytest.mark.parametrize(
    ("name", "cls"), [("dqn", DQNConfig), ("ppo", PPOConfig), ("sb3_dqn", SB3DQNConfig)]
)
def test_run_json_of_the_previous_version_loads(name, cls):
    run = json.loads((STORED / f"{name}_run.json").read_text())
    config = kind_of(run["preset"]).config_from_dict(run["agent"])
    assert type(config) is cls
    stored = {k: tuple(v) if isinstance(v, list) else v for k, v in run["agent"].items()}
    assert config.to_dict() == stored
