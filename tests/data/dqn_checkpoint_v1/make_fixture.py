"""Make the DQN checkpoint fixture of tests/agents/test_checkpoint_layout.py.

Run from the repository root at commit 866fcf4 (the checkpoint layout before its fields
were declared once): ``python tests/data/dqn_checkpoint_v1/make_fixture.py``. It writes

- ``checkpoint.pt``: a run of :data:`SEEDS` interrupted after :data:`STOP_AT` steps;
- ``expected.pt``: what the same run, never interrupted, ends with (episode rows, final
  online and target networks), so a resumed run can be compared with numbers the old
  code produced.

Those numbers hold on the CPU they were made on (an AVX-512 Intel Xeon): float rounding
differs between CPUs, and a few episodes turn a last-bit difference into another action.
``--another-cpu NAME``, run at the same commit on another CPU, writes ``expected.NAME.pt``:
the committed ``checkpoint.pt`` resumed there by the old code. The test accepts any one
of the ``expected*.pt`` files, bit for bit.
"""

from __future__ import annotations

import shutil
import sys
import tempfile
from pathlib import Path

import torch

from agents.config import DQNConfig
from agents.dqn import DQNTrainer
from lander.config import make_config

HERE = Path(__file__).resolve().parent
CONFIG = {
    "hidden": (8, 6),
    "lr": 1e-3,
    "target_sync_steps": 10,
    "eps_start": 0.5,
    "eps_decay_episodes": 4,
    "gamma": 0.9,
    "batch_size": 8,
    "replay_capacity": 300,
}
ENV = {"tmax_xy_n": 7000.0, "max_steps": 120}
SEEDS = [1, 2]
EPISODES = 3
STOP_AT = 137


def another_cpu(name: str) -> None:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        shutil.copy(HERE / "checkpoint.pt", Path(folder) / "checkpoint.pt")
        resumed = DQNTrainer.load_checkpoint(Path(folder))
        assert resumed.global_step == STOP_AT and resumed.run()
    torch.save(
        {"rows": resumed.rows, "params": resumed.params, "target": resumed.target},
        HERE / f"expected.{name}.pt",
    )


def main() -> None:
    if sys.argv[1:2] == ["--another-cpu"]:
        another_cpu(sys.argv[2])
        return
    torch.set_num_threads(1)
    config, env = DQNConfig(**CONFIG), make_config("nominal", **ENV)
    straight = DQNTrainer(config, env, SEEDS, EPISODES)
    straight.run()
    torch.save(
        {"rows": straight.rows, "params": straight.params, "target": straight.target},
        HERE / "expected.pt",
    )
    interrupted = DQNTrainer(config, env, SEEDS, EPISODES)
    interrupted.run(max_steps=STOP_AT)
    interrupted.save_checkpoint(HERE)


if __name__ == "__main__":
    main()
