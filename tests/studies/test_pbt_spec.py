"""``kind = "pbt"`` specs: what is refused (one line naming the field and the value), and
the search space as Tune perturbs it."""

from __future__ import annotations

import copy
import math
from typing import Any

import pytest

from agents.search_space import ParamSpec
from studies.pbt_space import TuneSpace, initial_configs
from studies.spec import SpecError, parse_spec

BASE = {
    "name": "pbt-spec",
    "kind": "pbt",
    "seeds": 2,
    "episodes": 6,
    "loss": "reward",
    "agent": {"preset": "untuned", "overrides": {"hidden": [8, 8], "batch_size": 8}},
    "search_space": {
        "lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
        "target_sync_steps": {"type": "int", "low": 40, "high": 100, "step": 5},
    },
    "pbt": {"population": 3, "interval_episodes": 2},
}


def _with(path: str, value: object) -> dict:
    data = copy.deepcopy(BASE)
    *parents, last = path.split("/")
    table: Any = data
    for key in parents:
        table = table.setdefault(key, {})
    if value is None:
        del table[last]
    else:
        table[last] = value
    return data


def test_the_base_spec_parses():
    spec = parse_spec(BASE)
    assert spec.pbt is not None and spec.pbt.milestones(spec.episodes) == [2, 4, 6]


@pytest.mark.parametrize(
    ("path", "value", "expected"),
    [
        ("pbt/scheduler", "asha", "pbt.scheduler: 'asha' is unknown; allowed: 'pbt', 'pb2'"),
        ("pbt/interval_episodes", 7, "pbt.interval_episodes: 7 with episodes = 6; allowed: 1 to 5"),
        ("pbt/interval_episodes", 6, "pbt.interval_episodes: 6 with episodes = 6; allowed: 1 to 5"),
        ("pbt/quantile", 0.7, "pbt.quantile: 0.7 is outside (0, 0.5]"),
        ("pbt/quantile", 0.0, "pbt.quantile: 0.0 is outside (0, 0.5]"),
        ("pbt/population", 1, "pbt.population: 1; allowed: an integer >= 2"),
        ("pbt/resample_probability", 1.5, "pbt.resample_probability: 1.5; allowed: a probability"),
        (
            "pbt/perturbation_factors",
            [1.2],
            "pbt.perturbation_factors: [1.2]; allowed: two numbers > 0, e.g. [1.2, 0.8]",
        ),
        (
            "pbt/perturbation_factors",
            [1.2, 0.8, 1.5],
            "pbt.perturbation_factors: [1.2, 0.8, 1.5]; allowed: two numbers > 0",
        ),
        (
            "search_space/hidden_1",
            {"type": "int", "low": 8, "high": 16},
            "search_space.hidden_1: a layer size cannot change while a member trains; "
            "allowed (perturbable): ['batch_size',",
        ),
        (
            "search_space/replay_capacity",
            {"type": "int", "low": 100, "high": 500},
            "search_space.replay_capacity: the replay memory's size cannot change",
        ),
        (
            "search_space/env.tmax_xy_n",
            {"type": "float", "low": 1e3, "high": 2e3},
            "search_space.env.tmax_xy_n: the environment cannot change while a member trains",
        ),
        (
            "search_space/k_demo",
            {"type": "int", "low": 1, "high": 4},
            "search_space.k_demo: k_demo needs a demonstration file; allowed: set demos = FILE",
        ),
        ("pbt", None, "pbt: a 'pbt' study needs a [pbt] table"),
        ("n_trials", 4, "n_trials: 4 is not used by a 'pbt' study"),
        ("pruner/type", "median", "pruner.type: 'median'; a 'pbt' study is scheduled by"),
        ("search_space", None, "search_space: a 'pbt' study needs the hyperparameters to perturb"),
        (
            "agent/preset",
            "ppo-default",
            "agent.preset: 'ppo-default' is a ppo preset; a 'pbt' study perturbs a DQN trainer "
            "mid-run; allowed: ['area-optimised', 'pretraining', 'raw-area', 'raw-reward', "
            "'reward-optimised', 'untuned']",
        ),
    ],
)
def test_a_bad_pbt_setting_is_one_line_naming_it(path, value, expected):
    data = _with(path, value)
    if path == "agent/preset":
        data["agent"].pop("overrides")
    with pytest.raises(SpecError) as err:
        parse_spec(data, "s.toml")
    message = str(err.value)
    assert "\n" not in message
    assert message.startswith(f"s.toml: {expected}"), message


def test_pb2_refuses_a_categorical_entry_and_area_needs_two_episodes_an_interval():
    data = _with("search_space/batch_size", {"type": "categorical", "choices": [8, 16]})
    data["pbt"]["scheduler"] = "pb2"
    with pytest.raises(SpecError, match="batch_size: scheduler = 'pb2' perturbs continuous"):
        parse_spec(data)
    pb2 = _with("pbt/scheduler", "pb2")
    pb2["pbt"]["resample_probability"] = 0.5  # a pbt-only setting pb2 would ignore
    with pytest.raises(SpecError, match=r"pbt\.resample_probability: only for scheduler = 'pbt'"):
        parse_spec(pb2)
    area = _with("pbt/interval_episodes", 1)
    area["loss"] = "area"
    with pytest.raises(SpecError, match="1 with episodes = 6 and loss = area; allowed: 2 to 5"):
        parse_spec(area)


def test_a_pbt_table_in_a_tpe_spec_is_refused():
    data = _with("kind", "tpe")
    data["n_trials"] = 2
    with pytest.raises(SpecError, match=r"pbt: a \[pbt\] table is only for kind = 'pbt'"):
        parse_spec(data)


def test_the_pbt_table_is_in_the_fingerprint():
    a = parse_spec(BASE).fingerprint()
    b = parse_spec(_with("pbt/quantile", 0.5)).fingerprint()
    assert a["pbt"]["quantile"] == 0.25 and b["pbt"]["quantile"] == 0.5


SPACE = {
    "lr": ParamSpec(type="float", low=1e-4, high=1e-2, log=True),
    "sync": ParamSpec(type="int", low=40, high=100, step=5, param="target_sync_steps"),
    "one_minus_gamma": ParamSpec(
        type="float", low=0.01, high=0.1, log=True, param="gamma", transform="one_minus"
    ),
}


def test_a_perturbed_config_is_put_back_in_range_and_on_its_step():
    space = TuneSpace.of(SPACE, "pbt")
    wild = {"lr": 0.5, "sync": 103.7, "one_minus_gamma": 0.0001}
    assert space.clip(wild) == {"lr": 1e-2, "sync": 100, "one_minus_gamma": 0.01}
    assert space.decode({"lr": 2e-3, "sync": 62, "one_minus_gamma": 0.05}) == {
        "lr": 2e-3,
        "target_sync_steps": 60,
        "gamma": pytest.approx(0.95),
    }


def test_pb2_searches_a_log_range_in_log10():
    space = TuneSpace.of(SPACE, "pb2")
    assert space.mutations()["lr"] == [pytest.approx(-4.0), pytest.approx(-2.0)]
    assert space.mutations()["sync"] == [40.0, 100.0]
    assert space.decode({"lr": -3.0, "sync": 40, "one_minus_gamma": -1.5})["lr"] == (
        pytest.approx(1e-3)
    )


def test_members_start_from_their_own_draws_in_range():
    space = TuneSpace.of(SPACE, "pbt")
    first = initial_configs(space, 4, study_seed=0)
    assert first == initial_configs(space, 4, study_seed=0)
    assert first != initial_configs(space, 4, study_seed=1)
    assert len({c["lr"] for c in first}) == 4
    assert initial_configs(space, 2, study_seed=0) == first[:2]  # a member's draw is its own
    for c in first:
        assert 1e-4 <= c["lr"] <= 1e-2 and c["sync"] % 5 == 0 and 40 <= c["sync"] <= 100
        assert math.isfinite(c["one_minus_gamma"])
