"""Spec validation: every error names the file and the field."""

import textwrap

import pytest

from studies.spec import SpecError, load_spec, parse_spec
from studies.spec_files import bundled_spec

BASE = {
    "name": "t",
    "kind": "tpe",
    "episodes": 5,
    "n_trials": 2,
    "search_space": {"lr": {"type": "float", "low": 1e-5, "high": 1e-3, "log": True}},
}


def test_every_bundled_spec_is_valid():
    import tomllib
    from pathlib import Path

    from studies.eqlm_grid import load_grid_spec

    specs = sorted(Path(bundled_spec("quickstart.toml")).parent.glob("*.toml"))
    assert len(specs) >= 7
    for path in specs:
        if tomllib.loads(path.read_text()).get("kind") == "eqlm-grid":
            grid = load_grid_spec(path)
            assert grid.pretrain.runs * grid.inits * grid.seeds >= 8
            continue
        spec = load_spec(path)
        assert spec.total_trials >= 1


def test_configs_from_parameters():
    spec = parse_spec({**BASE, "agent": {"preset": "reward-optimised"}})
    agent, env = spec.configs({"lr": 1e-4, "hidden_2": 99, "env.tmax_xy_n": 7000.0})
    assert agent.lr == 1e-4 and agent.hidden == (150, 99, 165)
    assert env.tmax_xy_n == 7000.0 and env.observation == "shaped"
    assert spec.seed_list == list(range(8))


def test_a_grid_over_presets_starts_each_trial_from_its_own_set():
    from agents.config import get_preset

    spec = parse_spec(
        {
            "name": "t",
            "kind": "grid",
            "episodes": 5,
            "agent": {"preset": "area-optimised", "overrides": {"eps_start": 0.2}},
            "grid": {"preset": ["area-optimised", "reward-optimised"]},
        }
    )
    for preset in ("area-optimised", "reward-optimised"):
        agent, _ = spec.configs({"preset": preset})
        assert agent == get_preset(preset, eps_start=0.2)
    assert spec.total_trials == 2


@pytest.mark.parametrize("name", ["kdemo-grid.toml", "appendix-a.toml"])
def test_a_spec_in_another_scenario_keeps_that_scenarios_thrust(name):
    """The chapter-4 presets were tuned with 11 kN lateral thrust; the chapter-5 and
    Appendix-A scenarios define their own (the demonstration file's action table)."""
    from lander.config import make_config

    spec = load_spec(bundled_spec(name))
    _, env = spec.configs({})
    scenario = make_config(spec.scenario)
    assert env.tmax_xy_n == scenario.tmax_xy_n != 11_000.0
    assert env.observation == "raw"


def test_a_grid_preset_of_another_agent_kind_is_refused():
    data = {
        "name": "t",
        "kind": "grid",
        "episodes": 5,
        "agent": {"preset": "area-optimised"},
        "grid": {"preset": ["reward-optimised", "ppo-gaudet"]},
    }
    with pytest.raises(SpecError) as err:
        parse_spec(data, "s.toml")
    assert str(err.value).startswith(
        "s.toml: grid.preset: the value 'ppo-gaudet' is not a dqn preset (agent.preset is "
        "'area-optimised'); allowed: ["
    )


@pytest.mark.parametrize(
    ("change", "match"),
    [
        ({"kind": "random"}, "kind"),
        ({"episodes": 0}, "episodes"),
        ({"agent": {"preset": "best"}}, "agent.preset"),
        (
            {"search_space": {"lr": {"type": "float", "low": 1.0, "high": 0.1}}},
            "low = 1.0 is greater",
        ),
        ({"search_space": {"lr": {"type": "float", "low": 0.0, "high": 0.1, "log": True}}}, "log"),
        ({"search_space": {"nope": {"type": "int", "low": 1, "high": 2}}}, "nope"),
        ({"search_space": {"env.nope": {"type": "int", "low": 1, "high": 2}}}, "env.nope"),
        ({"search_space": {"batch_size": {"type": "int", "low": 0, "high": 2}}}, "batch_size"),
        ({"seeds": [1, 1]}, "seeds"),
        ({"n_trials": None}, "n_trials"),
        ({"loss": "mse"}, "loss"),
        ({"colour": "red"}, "colour"),
        (  # k_demo is part of the batch_total minibatch, so it cannot exceed it
            {
                "demos": "d.npz",
                "batch_total": 104,
                "search_space": {"k_demo": {"type": "int", "low": 0, "high": 200}},
            },
            r"search_space.k_demo = 200 is more than batch_total = 104, .*allowed: 0 to 104",
        ),
        (
            {"search_space": {"k_demo": {"type": "int", "low": 0, "high": 26}}},
            r"search_space.k_demo: the value 26 gives k_demo = 26, which draws from a demo",
        ),
        (
            {"agent": {"preset": "pretraining"}},
            r"agent: preset 'pretraining' gives k_demo = 26, which draws from a demonstration",
        ),
        ({"demos": " ", "agent": {"preset": "pretraining"}}, r"demos: ' ' is empty; allowed"),
        (  # a file no trial draws from
            {"demos": "d.npz", "search_space": {"k_demo": {"type": "int", "low": 0, "high": 0}}},
            r"demos: every trial has k_demo = 0, so no demonstration would be drawn; allowed",
        ),
        (
            {"demos": "d.npz", "agent": {"preset": "ppo-default"}},
            r"demos: the ppo agent does not use demonstrations; allowed: no demos",
        ),
    ],
)
def test_bad_specs(change, match):
    with pytest.raises(SpecError, match=match) as info:
        parse_spec({**BASE, **change}, "my.toml")
    assert "my.toml" in str(info.value)


@pytest.mark.parametrize(
    ("change", "says"),
    [
        ({"num_trials": 3}, "my.toml: num_trials: unknown field; allowed: ['agent', "),
        (
            {"search_space": {"lr": {"type": "float", "low": 1e-4, "high": 1e-2, "lw": 3}}},
            "my.toml: search_space.lr.lw: unknown field; allowed: ['at_most', 'choices', 'high', ",
        ),
        (
            {"parallel": {"workers": 2}},
            "my.toml: parallel.workers: unknown field; allowed: ['checkpoint_every_steps', ",
        ),
    ],
)
def test_an_unknown_field_is_named_with_the_fields_allowed_there(change, says):
    with pytest.raises(SpecError) as info:
        parse_spec({**BASE, **change}, "my.toml")
    assert str(info.value).startswith(says), str(info.value)


def test_bad_files(tmp_path):
    with pytest.raises(SpecError, match="no such spec"):
        load_spec(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = \n")
    with pytest.raises(SpecError, match="not valid TOML"):
        load_spec(bad)
    grid = tmp_path / "grid.toml"
    grid.write_text(
        textwrap.dedent("""
        name = "g"
        kind = "grid"
        episodes = 3
        [grid]
        "env.tmax_xy_n" = [5000.0, 6000.0]
        gamma = [0.9, 0.95]
    """)
    )
    assert load_spec(grid).total_trials == 4


@pytest.mark.parametrize(
    ("change", "key"),
    [
        (
            {"search_space": {"lr": {"type": "float", "low": 1e-5, "high": 1e-2, "log": True}}},
            "search_space",
        ),
        ({"bootstrap": {"n_resamples": 500}}, "bootstrap"),
        ({"bootstrap": {"confidence": 0.9}}, "bootstrap"),
        ({"loss_last_n": 100}, "loss_last_n"),
        ({"batch_total": 104}, "batch_total"),
        ({"episodes": 6}, "episodes"),
    ],
)
def test_fingerprint_covers_what_changes_a_trial_value(change, key):
    base = parse_spec(BASE).fingerprint()
    changed = parse_spec({**BASE, **change}).fingerprint()
    assert [k for k in base if base[k] != changed[k]] == [key]


def test_fingerprint_covers_the_grid_and_the_search_space_function():
    grid = {"name": "g", "kind": "grid", "episodes": 3, "grid": {"gamma": [0.9, 0.95]}}
    a = parse_spec(grid).fingerprint()
    b = parse_spec({**grid, "grid": {"gamma": [0.9, 0.99]}}).fingerprint()
    assert a["grid"] == {"gamma": [0.9, 0.95]} and b["grid"] == {"gamma": [0.9, 0.99]}
    ppo = {
        "name": "p",
        "kind": "tpe",
        "episodes": 3,
        "n_trials": 1,
        "agent": {"preset": "ppo-default"},
        "search_space_fn": "sample_ppo_params",
    }
    assert parse_spec(ppo).fingerprint()["search_space_fn"] == "sample_ppo_params"


WITH_DEMOS = {**BASE, "agent": {"preset": "pretraining"}, "demos": "runs/demos.npz"}
"""A spec whose trials draw 26 of each minibatch from its demonstration file."""


def test_fingerprint_covers_the_demonstration_file():
    base = parse_spec(WITH_DEMOS).fingerprint()
    changed = parse_spec({**WITH_DEMOS, "demos": "runs/other.npz"}).fingerprint()
    assert [k for k in base if base[k] != changed[k]] == ["demos"]


def test_the_demos_fingerprint_is_the_file_name_only():
    a = parse_spec({**WITH_DEMOS, "demos": "/home/me/demos.npz"}).fingerprint()
    b = parse_spec({**WITH_DEMOS, "demos": "/elsewhere/demos.npz"}).fingerprint()
    assert a == b and a["demos"] == "demos.npz"


def test_fingerprints_of_the_previous_version_are_unchanged():
    """Stored studies compare fingerprints on resume: every spec the fixture holds (the
    bundled specs of commit 866fcf4 and its extra specs) must give the stored value.
    Specs bundled since then have no stored studies of that commit to match. A key added
    since (``test_episodes``) is not compared on resume with a study that lacks it, so
    each fingerprint must give the stored value on the stored keys, and add only keys."""
    import importlib.util
    import json
    from pathlib import Path

    fixture = Path(__file__).parents[1] / "data" / "spec_fingerprints_v11"
    spec = importlib.util.spec_from_file_location("fingerprints_v11", fixture / "make_fixture.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    stored = json.loads((fixture / "fingerprints.json").read_text())
    now = module.fingerprints()
    assert {name: {k: now[name][k] for k in stored[name]} for name in stored} == stored
    added = {k for name in stored for k in set(now[name]) - set(stored[name])}
    assert added == {"test_episodes"}


def test_a_whole_layer_list_parameter_is_refused_for_layered_agents():
    space = {"hidden": {"type": "categorical", "choices": [[16, 16]]}}
    with pytest.raises(SpecError, match="hidden_1, hidden_2"):
        parse_spec({**BASE, "search_space": space}, "my.toml")
