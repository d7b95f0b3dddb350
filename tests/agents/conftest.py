import numpy as np
import pytest
import torch

from lander.config import EnvConfig, make_config
from lander.demo_file import Demonstrations, metadata_for, save_demonstrations
from lander.vector import PoweredDescentVectorEnv


@pytest.fixture(autouse=True)
def one_thread():
    torch.set_num_threads(1)


def synthetic_demos(config: EnvConfig, n_steps: int = 300, seed: int = 0) -> Demonstrations:
    """Transitions of a fixed action sequence, stored exactly as the agent would see them."""
    env = PoweredDescentVectorEnv(1, config=config)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    rows = []
    for _ in range(n_steps):
        a = rng.integers(env.actions.n, size=1)
        nxt, r, term, _, info = env.step(a)
        rows.append((obs[0], a[0], r[0], info["final_obs"][0], term[0]))
        obs = nxt
    o, a, r, n, t = (np.array(x) for x in zip(*rows, strict=True))
    return Demonstrations(o, a, r, n, t, metadata_for(config))


@pytest.fixture
def demo_file(tmp_path):
    config = make_config("nominal")
    return save_demonstrations(tmp_path / "demos.npz", synthetic_demos(config), config)


def slow_descent_env(push_z_n: float = -80.0) -> EnvConfig:
    """Episodes that start 25 m up, sinking slowly, with a 10 m hand-over: with half
    thrust every episode reaches the 10 m band at about 5 m/s, slow enough for 12 kN to
    stop (6.8 m/s would not be).

    Horizontal disturbances are random; the vertical one is a constant ``push_z_n`` the
    optimiser does not know about. Its plan ends at r_z = 0 with v = 0, so a downward push
    (< 0) makes every open-loop terminal descent touch down before the plan ends (landed)
    and an upward one leaves every lander above the ground when the plan ends (not landed).
    """
    return make_config(
        "disturbed",
        handover_altitude_m=10.0,
        init_distribution="normal",
        init_position_mean_m=(2.0, 1.0, 25.0),
        init_position_std_m=0.5,
        init_velocity_mean_mps=(0.0, 0.0, -2.0),
        init_velocity_std_mps=0.2,
        disturbance_mean_n=(0.0, 0.0, push_z_n),
        disturbance_std_n=(100.0, 100.0, 0.0),
    )


def eqlm_memories(trainer, env: EnvConfig):
    """The EQLM memories of a trained DQN's seed 0: its replay memory, then synthetic
    random and demonstration memories (300 and 200 transitions): (agent, random, demos)."""
    from agents.eqlm_agent import Memory

    size = trainer.memory.size
    mem = Memory(
        trainer.memory.obs[0, :size].numpy(),
        trainer.memory.action[0, :size].numpy(),
        trainer.memory.reward[0, :size].numpy().astype(float),
        trainer.memory.next_obs[0, :size].numpy(),
        trainer.memory.done[0, :size].numpy().astype(float),
    )
    d = synthetic_demos(env, 200, seed=1)
    demo = Memory(d.obs, d.action, d.reward, d.next_obs, d.terminated.astype(float))
    r = synthetic_demos(env, 300, seed=2)
    rand = Memory(r.obs, r.action, r.reward, r.next_obs, r.terminated.astype(float))
    return mem, rand, demo
