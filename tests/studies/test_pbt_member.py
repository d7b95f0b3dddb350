"""A population member's moves on a real DQN trainer (no Ray): restore, clone, perturb."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.dqn import DQNTrainer
from studies.pbt_member import (
    MemberState,
    apply_hyperparameters,
    load_member,
    replay_schedule,
    save_member,
    take_over,
    train_to,
)
from studies.spec import parse_spec

SPEC = {
    "name": "member",
    "kind": "pbt",
    "seeds": [3, 5],
    "episodes": 4,
    "loss": "reward",
    "agent": {
        "preset": "untuned",
        "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
    },
    "env": {"scenario": "nominal", "overrides": {"max_steps": 30}},
    "search_space": {
        "lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True},
        "eps_start": {"type": "float", "low": 0.1, "high": 0.9},
    },
    "pbt": {"population": 2, "interval_episodes": 2},
    "bootstrap": {"n_resamples": 200},
}
PARAMS = {"lr": 1e-3, "eps_start": 0.5}


@pytest.fixture(scope="module")
def spec():
    torch.set_num_threads(1)
    return parse_spec(SPEC)


def _trainer(spec, params=PARAMS):
    agent, env = spec.configs(params)
    return DQNTrainer(agent, env, spec.seed_list, spec.episodes)


def _same_weights(a, b):
    return all(torch.equal(x, y) for x, y in zip(a.params, b.params, strict=True))


def _at_two(spec, tmp_path, member=0):
    """A member trained to 2 episodes and checkpointed, as a member reports."""
    trainer = _trainer(spec)
    train_to(trainer, 2)
    state = MemberState(member)
    state.follow(PARAMS)
    state.episodes = 2
    save_member(trainer, state, tmp_path)
    return trainer


def test_a_member_restored_from_its_own_checkpoint_goes_on_bit_for_bit(spec, tmp_path):
    straight = _at_two(spec, tmp_path)
    train_to(straight, 4)
    trainer, state = load_member(tmp_path)
    agent, _ = spec.configs(PARAMS)
    state = take_over(trainer, state, 0, 2, agent, PARAMS)
    train_to(trainer, 4)
    assert trainer.rows == straight.rows
    assert _same_weights(trainer, straight)
    assert state.lineage == [] and len(state.schedule) == 1  # nothing cloned or changed


def test_a_clone_starts_from_the_donor_state_and_explores_otherwise(spec, tmp_path):
    donor = _at_two(spec, tmp_path, member=0)
    clone, state = load_member(tmp_path)
    agent, _ = spec.configs(PARAMS)
    state = take_over(clone, state, 1, 2, agent, PARAMS)
    # the donor's networks, target, optimiser and replay memory ...
    assert _same_weights(clone, donor)
    assert all(torch.equal(x, y) for x, y in zip(clone.target, donor.target, strict=True))
    assert clone.memory.size == donor.memory.size
    assert clone.rows == donor.rows
    # ... with its own random streams: other exploration draws, other minibatches
    assert [g.random() for g in clone.explore_rngs] != [g.random() for g in donor.explore_rngs]
    assert [g.random() for g in clone.sample_rngs] != [g.random() for g in donor.sample_rngs]
    assert state.lineage == [{"at_episodes": 2, "member": 1, "donor": 0, "generation": 1}]
    # the donor's stretch, then its own (same values, another member's trainer)
    assert [(s["from_episodes"], s["member"]) for s in state.schedule] == [(0, 0), (2, 1)]


def test_a_clone_trains_on_differently_from_its_donor(spec, tmp_path):
    donor = _at_two(spec, tmp_path, member=0)
    clone, state = load_member(tmp_path)
    agent, _ = spec.configs(PARAMS)
    take_over(clone, state, 1, 2, agent, PARAMS)
    train_to(donor, 3)
    train_to(clone, 3)
    assert [r["return"] for r in clone.rows[4:]] != [r["return"] for r in donor.rows[4:]]


def test_perturbed_hyperparameters_reach_the_restored_trainer(spec, tmp_path):
    _at_two(spec, tmp_path)
    trainer, state = load_member(tmp_path)
    new = {"lr": 4e-3, "eps_start": 0.2}
    agent, _ = spec.configs(new)
    state = take_over(trainer, state, 0, 2, agent, new)
    assert {g["lr"] for g in trainer.optimizer.param_groups} == {4e-3}
    assert trainer.config.eps_start == 0.2
    eps = 0.2 - 2 / agent.eps_decay_episodes * (0.2 - agent.eps_final)
    assert trainer.epsilons() == pytest.approx([eps, eps])
    assert [s["params"] for s in state.schedule] == [PARAMS, new]
    assert [s["from_episodes"] for s in state.schedule] == [0, 2]


def test_a_layer_size_change_is_refused_by_name(spec):
    trainer = _trainer(spec)
    with pytest.raises(ValueError, match=r"cannot change \['hidden'\]"):
        apply_hyperparameters(trainer, trainer.config.replace(hidden=(8, 9)))


def test_a_replayed_schedule_switches_where_the_member_did(spec):
    schedule = [
        {"from_episodes": 0, "member": 0, "params": PARAMS},
        {"from_episodes": 2, "member": 1, "params": {"lr": 5e-3, "eps_start": 0.9}},
    ]
    replayed = replay_schedule(spec, schedule, [7, 8])
    agent, env = spec.configs(PARAMS)
    by_hand = DQNTrainer(agent, env, [7, 8], spec.episodes)
    train_to(by_hand, 2)
    constant = DQNTrainer(agent, env, [7, 8], spec.episodes)
    constant.run()
    apply_hyperparameters(by_hand, spec.configs(schedule[1]["params"])[0])
    by_hand.run()
    assert replayed.rows == by_hand.rows
    assert replayed.config.lr == 5e-3
    # the same start (every row before the switch), another end than without the switch
    assert replayed.rows[:4] == constant.rows[:4]
    assert not np.allclose(
        [r["return"] for r in replayed.rows], [r["return"] for r in constant.rows]
    )
