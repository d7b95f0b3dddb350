"""An EQLM agent's numbers do not depend on which other agents share its batch.

The grid batches cells of one pretraining run (``cells_per_task``); a refined pair adds
cells to a batch, a resumed grid batches the missing cells afresh, and Tables 6.4-6.8
rebuild the chosen agent alone. Each must give the agent the numbers it had in the grid.
"""

import numpy as np
import pandas as pd

from agents.dqn import DQNTrainer
from agents.eqlm_agent import EQLMAgents, EQLMConfig, run_online
from lander.config import make_config

from .conftest import eqlm_memories
from .test_dqn import SMALL

# (init seed, update seed, training-env seed, test-env seed) of three agents; the first is
# the one we follow, the others are its batch-mates.
AGENTS = ((5, 50, 500, 5000), (6, 61, 601, 6001), (7, 72, 702, 7002))


def _pretrained():
    env = make_config("disturbed", observation="raw")
    trainer = DQNTrainer(SMALL, env, [0], 2)
    trainer.run()
    mem, rand, demo = eqlm_memories(trainer, env)
    params = [p.detach().clone() for p in trainer.params]
    target = [p.detach().clone() for p in trainer.target]
    return env, params, target, mem, rand, demo


def _fly(pretrained, which: list[int]) -> tuple[EQLMAgents, np.ndarray, pd.DataFrame]:
    """Agents ``which`` of AGENTS in one batch: 3 training episodes, then 3 test episodes;
    the agents, their output layers after training, and the test episodes."""
    env, params, target, mem, rand, demo = pretrained
    n = len(which)
    agents = EQLMAgents.from_pretrained(
        [p.repeat(n, *([1] * (p.dim() - 1))) for p in params],
        [p.repeat(n, *([1] * (p.dim() - 1))) for p in target],
        EQLMConfig(n_init=100, gamma=SMALL.gamma),
        mem,
        rand,
        demo,
        init_seeds=[AGENTS[i][0] for i in which],
        update_seeds=[AGENTS[i][1] for i in which],
    )
    train = run_online(agents, env, 3, [AGENTS[i][2] for i in which])
    # Episodes of different lengths: batch-mates fly on after an agent's last episode.
    assert train.groupby("agent")["episode_steps"].sum().nunique() == n
    trained = agents.beta.copy()
    test = run_online(agents, env, 3, [AGENTS[i][3] for i in which])
    return agents, trained, test


def _rows(frame: pd.DataFrame, agent: int) -> pd.DataFrame:
    return frame[frame.agent == agent].drop(columns="agent").reset_index(drop=True)


def test_an_agent_alone_and_in_a_batch_gives_the_same_numbers():
    pretrained = _pretrained()
    alone, alone_trained, alone_test = _fly(pretrained, [0])
    batch, batch_trained, batch_test = _fly(pretrained, [1, 0, 2])
    np.testing.assert_array_equal(alone_trained[0], batch_trained[1])
    pd.testing.assert_frame_equal(_rows(alone_test, 0), _rows(batch_test, 1))
    np.testing.assert_array_equal(alone.beta[0], batch.beta[1])
    np.testing.assert_array_equal(alone.P[0], batch.P[1])
