"""DQN: TD targets, schedules, replay, demonstrations and the seed invariants."""

import numpy as np
import pandas as pd
import pytest
import torch

from agents.config import PRESET_ENVIRONMENTS, PRESETS, AgentConfigError, DQNConfig, get_preset
from agents.dqn import DQNTrainer, train
from agents.qnet import forward
from agents.replay import Batch, ReplayMemory
from lander.config import make_config
from lander.demo_file import DemoFileError, load_demonstrations, save_demonstrations

from .conftest import synthetic_demos

SMALL = DQNConfig(
    hidden=(16, 12),
    lr=1e-3,
    target_sync_steps=10,
    eps_start=0.5,
    eps_decay_episodes=4,
    gamma=0.9,
    batch_size=8,
    replay_capacity=2000,
)
ENV = make_config("nominal")


def assert_params_equal(a, b):
    for x, y in zip(a, b, strict=True):
        assert torch.equal(x, y)


def test_td_targets_on_a_hand_made_minibatch():
    trainer = DQNTrainer(SMALL, ENV, [0], 1)
    obs = torch.randn(1, 4, 5)
    nxt = torch.randn(1, 4, 5)
    batch = Batch(
        obs,
        torch.tensor([[0, 3, 26, 5]]),
        torch.tensor([[1.0, -2.0, 0.5, 0.0]]),
        nxt,
        torch.tensor([[0.0, 1.0, 0.0, 1.0]]),
    )
    per_seed, finite = trainer.td_loss(batch)
    with torch.no_grad():
        q = forward(trainer.params, obs)[0].numpy()
        q_next = forward(trainer.target, nxt)[0].numpy()
    y = np.array([1.0, -2.0, 0.5, 0.0]) + 0.9 * np.array([1, 0, 1, 0]) * q_next.max(axis=1)
    want = np.mean((y - q[np.arange(4), [0, 3, 26, 5]]) ** 2)
    assert per_seed.item() == pytest.approx(want, rel=1e-5)
    assert finite.item()


def test_target_network_is_copied_every_c_steps():
    trainer = DQNTrainer(SMALL, ENV, [0, 1], 5)
    for step in range(1, 41):
        trainer.step()
        same = all(
            torch.equal(p.detach(), t) for p, t in zip(trainer.params, trainer.target, strict=True)
        )
        if step >= SMALL.batch_size:  # learning has started: params move every step
            assert same == (step % SMALL.target_sync_steps == 0), step


def test_epsilon_schedule_eq_2_11():
    c = DQNConfig(eps_start=0.5, eps_final=0.1, eps_decay_episodes=4)
    assert [c.epsilon(e) for e in range(6)] == pytest.approx([0.5, 0.4, 0.3, 0.2, 0.1, 0.1])
    assert DQNConfig(eps_start=0.3, eps_decay_episodes=3).epsilon(10) == 0.0


def test_epsilon_recorded_per_episode():
    result = train(SMALL, ENV, [4], 6)
    assert result.episodes["epsilon"].tolist() == pytest.approx([0.5, 0.375, 0.25, 0.125, 0, 0])


def test_fifo_replay_overwrites_the_oldest():
    mem = ReplayMemory(2, capacity=3, obs_dim=1)
    for t in range(5):
        v = np.array([[t], [10 + t]], dtype=np.float32)
        mem.add(v, np.array([t, t]), np.array([t, t], float), v, np.array([False, True]))
    assert mem.size == 3 and mem.position == 2
    assert sorted(mem.obs[0, :, 0].tolist()) == [2.0, 3.0, 4.0]
    assert sorted(mem.obs[1, :, 0].tolist()) == [12.0, 13.0, 14.0]
    assert mem.done[1].tolist() == [1.0, 1.0, 1.0]


def test_demonstration_mixing(demo_file):
    demos = load_demonstrations(demo_file)
    config = SMALL.replace(batch_size=6, k_demo=2)
    trainer = DQNTrainer(config, ENV, [0, 1], 2, demos)
    for _ in range(10):
        trainer.step()
    batch = trainer.sample_batch()
    assert batch.obs.shape == (2, 8, 5)
    demo_rows = {tuple(r) for r in np.round(demos.obs, 5).tolist()}
    tail = np.round(batch.obs[:, 6:].numpy(), 5).reshape(-1, 5).tolist()
    assert all(tuple(r) in demo_rows for r in tail)
    head = np.round(batch.obs[:, :6].numpy(), 5).reshape(-1, 5).tolist()
    assert not any(tuple(r) in demo_rows for r in head)


def test_seeds_differ():
    result = train(SMALL, ENV, [0, 1, 2], 2)
    first = result.episodes.groupby("seed")["return"].first()
    assert first.nunique() == 3
    assert not torch.equal(result.params[0][0], result.params[0][1])


def test_a_seed_is_the_same_alone_or_in_a_batch_of_eight():
    alone = train(SMALL, ENV, [5], 4)
    batch = train(SMALL, ENV, [0, 1, 2, 3, 4, 5, 6, 7], 4)
    mine = batch.episodes[batch.episodes.seed == 5].reset_index(drop=True)
    pd.testing.assert_frame_equal(alone.episodes, mine, check_exact=True)
    for p1, p8 in zip(alone.params, batch.params, strict=True):
        assert torch.equal(p1[0], p8[5])


def test_same_config_and_seed_twice():
    a, b = train(SMALL, ENV, [3, 9], 3), train(SMALL, ENV, [3, 9], 3)
    pd.testing.assert_frame_equal(a.episodes, b.episodes, check_exact=True)
    assert_params_equal(a.params, b.params)


def test_checkpoint_resume_is_bit_for_bit(tmp_path, demo_file):
    demos = load_demonstrations(demo_file)
    config = SMALL.replace(k_demo=3)
    straight = DQNTrainer(config, ENV, [1, 2], 4, demos)
    straight.run()
    interrupted = DQNTrainer(config, ENV, [1, 2], 4, demos)
    assert not interrupted.run(max_steps=137, checkpoint_dir=tmp_path)
    del interrupted
    resumed = DQNTrainer.load_checkpoint(tmp_path, demos)
    assert resumed.run()
    pd.testing.assert_frame_equal(
        straight.result().episodes, resumed.result().episodes, check_exact=True
    )
    assert_params_equal(straight.params, resumed.params)
    assert_params_equal(straight.target, resumed.target)


def test_a_diverging_seed_is_stopped_and_the_others_carry_on():
    reference = train(SMALL, ENV, [0, 2], 3)
    trainer = DQNTrainer(SMALL, ENV, [0, 1, 2], 3)
    with torch.no_grad():
        trainer.params[-2][1] = float("inf")  # seed 1's output layer
    trainer.run()
    result = trainer.result()
    assert result.diverged == {1: 1}
    others = result.episodes[result.episodes.seed != 1].reset_index(drop=True)
    pd.testing.assert_frame_equal(reference.episodes, others, check_exact=True)
    assert (result.episodes.seed == 1).sum() == 0


@pytest.mark.parametrize("name", sorted(PRESETS))
def test_every_preset_smoke(name, tmp_path):
    scenario, overrides = PRESET_ENVIRONMENTS[name]
    env = make_config(scenario, **overrides)
    config = get_preset(name, replay_capacity=500)
    demos = synthetic_demos(env, 100) if config.k_demo else None
    result = train(config, env, [0], 1, demos)
    assert len(result.episodes) == 1 and np.isfinite(result.episodes["return"]).all()


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"batch_size": 0}, "batch_size"),
        ({"lr": 0.0}, "lr"),
        ({"lr": -1e-3}, "lr"),
        ({"hidden": (16, 0)}, "hidden"),
        ({"hidden": ()}, "hidden"),
        ({"gamma": 1.5}, "gamma"),
        ({"k_demo": -1}, "k_demo"),
        ({"eps_start": 2.0}, "eps_start"),
    ],
)
def test_invalid_hyperparameters(overrides, field):
    with pytest.raises(AgentConfigError, match=field):
        SMALL.replace(**overrides)


def test_k_demo_without_demonstrations_fails_before_training():
    with pytest.raises(AgentConfigError, match="demonstration"):
        DQNTrainer(SMALL.replace(k_demo=4), ENV, [0], 1)


def test_mismatched_demonstration_file(tmp_path):
    raw = make_config("nominal", observation="raw")
    path = save_demonstrations(tmp_path / "raw.npz", synthetic_demos(raw, 20), raw)
    with pytest.raises(DemoFileError, match="observations"):
        DQNTrainer(SMALL.replace(k_demo=2), ENV, [0], 1, load_demonstrations(path))
    other = make_config("nominal", tmax_xy_n=9000.0)
    path2 = save_demonstrations(tmp_path / "t.npz", synthetic_demos(other, 20), other)
    with pytest.raises(DemoFileError, match="action table"):
        DQNTrainer(SMALL.replace(k_demo=2), ENV, [0], 1, load_demonstrations(path2))
    with pytest.raises(DemoFileError, match="does not exist"):
        load_demonstrations(tmp_path / "missing.npz")


def test_unknown_preset():
    with pytest.raises(AgentConfigError, match="reward-optimised"):
        get_preset("best")
