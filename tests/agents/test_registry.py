"""The AgentKind contract's weights: saved under the new name, read back under the new
and the names stored folders have, and flown again as the policy they were."""

from __future__ import annotations

import pandas as pd
import pytest
import torch

from agents.registry import TrainOutput, kind_of


def test_weights_are_saved_as_network_seed_and_read_back(tmp_path):
    kind = kind_of("ppo-default")
    weights = [{"w": torch.full((2,), float(s))} for s in (3, 4)]
    output = TrainOutput(episodes=None, policies=[], seeds=[3, 4], weights=weights)  # type: ignore[arg-type]
    kind.save_weights(output, tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["network_seed3.pt", "network_seed4.pt"]
    assert torch.equal(kind.load_weights(tmp_path, 4)["w"], torch.full((2,), 4.0))


@pytest.mark.parametrize("stored", ["policy_seed7.pt", "qnetwork.pt"])
def test_stored_folders_with_older_network_names_are_read(tmp_path, stored):
    torch.save({"w": torch.ones(3)}, tmp_path / stored)
    assert torch.equal(kind_of("sb3-dqn").load_weights(tmp_path, 7)["w"], torch.ones(3))
    with pytest.raises(FileNotFoundError, match=r"network_seed8\.pt"):
        kind_of("sb3-dqn").load_weights(tmp_path / "elsewhere", 8)


def test_the_new_name_wins_over_an_older_one(tmp_path):
    torch.save({"w": torch.zeros(1)}, tmp_path / "policy_seed2.pt")
    torch.save({"w": torch.ones(1)}, tmp_path / "network_seed2.pt")
    assert torch.equal(kind_of("ppo-default").load_weights(tmp_path, 2)["w"], torch.ones(1))


def test_a_saved_dqn_network_flies_as_the_policy_it_was_trained_as(tmp_path):
    from agents.config import PRESET_ENVIRONMENTS
    from lander.config import make_config

    kind = kind_of("reward-optimised")
    scenario, overrides = PRESET_ENVIRONMENTS["reward-optimised"]
    env = make_config(scenario, **overrides)
    output = kind.train(kind.make_config("reward-optimised"), env, [3, 5], 2)
    kind.save_weights(output, tmp_path)
    assert kind.policy_of is not None
    flown = {}
    for policy, seed in zip(output.policies, output.seeds, strict=True):
        _, trained = kind.evaluate(policy, 6, env, 3)
        _, saved = kind.evaluate(kind.policy_of(kind.load_weights(tmp_path, seed)), 6, env, 3)
        pd.testing.assert_frame_equal(saved, trained)
        flown[seed] = saved
    # the same test episodes flown by the two seeds' networks differ: the weights matter
    assert not flown[3].equals(flown[5])
