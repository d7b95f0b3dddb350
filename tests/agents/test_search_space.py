"""Search spaces as data: PPO's declared space asks Optuna exactly what the zoo-style
function it replaces asked (so a stored PPO study resumes to the same numbers), and every
kind's declared space is valid for its config."""

from __future__ import annotations

from typing import Any

import optuna
import pytest

from agents.registry import AGENTS
from agents.search_space import suggest
from studies.spec import SpecError, parse_spec


def sample_ppo_params_866fcf4(trial: Any) -> dict[str, Any]:
    """``agents.sb3_agents.sample_ppo_params`` as commit 866fcf4 had it (the reference)."""
    batch_size = trial.suggest_categorical("batch_size", [32, 64, 128, 256])
    n_steps = trial.suggest_categorical("n_steps", [256, 512, 1024, 2048])
    gamma = 1 - trial.suggest_float("one_minus_gamma", 1e-3, 0.1, log=True)
    trial.set_user_attr("gamma", gamma)
    return {
        "batch_size": min(batch_size, n_steps),
        "n_steps": n_steps,
        "gamma": gamma,
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 1e-3, log=True),
        "ent_coef": trial.suggest_float("ent_coef", 1e-8, 0.1, log=True),
        "clip_range": trial.suggest_categorical("clip_range", [0.1, 0.2, 0.3]),
        "n_epochs": trial.suggest_categorical("n_epochs", [5, 10, 20]),
        "gae_lambda": trial.suggest_categorical("gae_lambda", [0.9, 0.95, 0.98]),
        "net_arch": {"small": (64, 64), "medium": (256, 256)}[
            trial.suggest_categorical("net_arch", ["small", "medium"])
        ],
    }


def _run(sample: Any, n_trials: int = 14) -> tuple[optuna.Study, list[dict[str, Any]]]:
    """A TPE study (random start-up trials, then model-based ones) over ``sample``."""
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(
        seed=5, multivariate=True, constant_liar=True, n_startup_trials=4
    )
    study = optuna.create_study(sampler=sampler)
    returned: list[dict[str, Any]] = []
    for _ in range(n_trials):
        trial = study.ask()
        params = sample(trial)
        returned.append(params)
        value = params["learning_rate"] * 1e3 + params["gamma"] + params["batch_size"] / 256
        study.tell(trial, value)
    return study, returned


def test_ppo_declared_space_asks_what_the_old_function_asked():
    from studies.kinds.optuna_study import suggest as engine_suggest

    old_study, old_params = _run(sample_ppo_params_866fcf4)
    spec = parse_spec(
        {
            "name": "p",
            "kind": "tpe",
            "episodes": 3,
            "n_trials": 1,
            "agent": {"preset": "ppo-default"},
            "search_space_fn": "sample_ppo_params",
        }
    )
    for sample in (
        lambda trial: suggest(trial, spec.search_space_in_effect()),
        lambda trial: engine_suggest(trial, spec),  # what the engine calls
    ):
        study, params = _run(sample)
        assert params == old_params
        for new, old in zip(study.trials, old_study.trials, strict=True):
            assert new.params == old.params and new.user_attrs == old.user_attrs
            assert new.distributions == old.distributions
            assert list(new.params) == list(old.params)  # the order of suggestion


@pytest.mark.parametrize("kind", sorted(AGENTS))
def test_every_kind_declares_a_default_space_its_config_accepts(kind):
    agent = AGENTS[kind]
    preset = sorted(agent.presets)[0]
    spec = parse_spec(
        {
            "name": "k",
            "kind": "tpe",
            "episodes": 3,
            "n_trials": 1,
            "agent": {"preset": preset},
            "search_space_fn": agent.search_space_name,
        }
    )
    assert spec.search_space_in_effect() == dict(agent.search_space)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(5):
        config, _ = spec.configs(suggest(study.ask(), spec.search_space_in_effect()))
        assert isinstance(config, agent.config_type)


def test_a_toml_search_space_may_reparametrise_like_a_declared_one():
    space = {
        "one_minus_gamma": {
            "type": "float",
            "low": 1e-3,
            "high": 0.1,
            "log": True,
            "param": "gamma",
            "transform": "one_minus",
            "record": True,
        },
        "batch_size": {"type": "categorical", "choices": [64, 512], "at_most": "n_steps"},
        "n_steps": {"type": "categorical", "choices": [128, 256]},
    }
    spec = parse_spec(
        {
            "name": "t",
            "kind": "tpe",
            "episodes": 3,
            "n_trials": 1,
            "agent": {"preset": "ppo-default"},
            "search_space": space,
        }
    )
    trial = optuna.trial.FixedTrial({"one_minus_gamma": 0.01, "batch_size": 512, "n_steps": 256})
    params = suggest(trial, spec.search_space_in_effect())
    assert params == {"gamma": 0.99, "batch_size": 256, "n_steps": 256}
    assert trial.user_attrs == {"gamma": 0.99}
    with pytest.raises(SpecError, match="at_most"):
        parse_spec({**spec.model_dump(), "search_space": {"batch_size": space["batch_size"]}})
