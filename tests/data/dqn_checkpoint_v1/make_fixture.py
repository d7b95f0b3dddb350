"""Make the DQN checkpoint fixture of tests/agents/test_checkpoint_layout.py.

Run from the repository root at commit 866fcf4 (the checkpoint layout before its fields
were declared once): ``python tests/data/dqn_checkpoint_v1/make_fixture.py``. It writes

- ``checkpoint.pt``: a run of :data:`SEEDS` interrupted after :data:`STOP_AT` steps;
- ``expected.pt``: what the same run, never interrupted, ends with (episode rows, final
  online and target networks), so a resumed run can be compared with numbers the old
  code produced.

The numbers are those of the portable arithmetic level (``lander.numerics``), which the
suite runs at: in the old checkout, with today's ``lander`` (so that the old tree's
packages are the ones imported), ``lander numerics -- env PYTHONPATH=. python
tests/data/dqn_checkpoint_v1/make_fixture.py`` (it refuses otherwise). ``--expected-only``
keeps the committed ``checkpoint.pt`` (written at an AVX-512 Xeon's own kernels) and
writes ``expected.pt``: that checkpoint resumed by the old code. The committed
``expected.pt`` was made so on an AVX2 AMD EPYC, whose own kernels are the portable
level's (before the level existed: then named ``expected.avx2-amd-epyc.pt``).
The code of 866fcf4 run at the portable level on an AMD EPYC of family 26 with
AVX-512 (2026-12-24) wrote the same numbers bit for bit.

Rebased once since: the kernels of ``agents/kernels.py`` change the numbers on purpose, so
``expected.pt`` was made again with ``--expected-only`` by today's code, in its own
checkout, on that AMD EPYC. ``checkpoint.pt`` is still the one the Xeon wrote.
"""

from __future__ import annotations

import os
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


def check_portable() -> None:
    """Refuse to make numbers at another level than the suite's."""
    if os.environ.get("NPY_ENABLE_CPU_FEATURES") != "X86_V3":
        raise SystemExit("run at the portable level: lander numerics -- python " + __file__)


def expected_only() -> None:
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as folder:
        shutil.copy(HERE / "checkpoint.pt", Path(folder) / "checkpoint.pt")
        resumed = DQNTrainer.load_checkpoint(Path(folder))
        assert resumed.global_step == STOP_AT and resumed.run()
    torch.save(
        {"rows": resumed.rows, "params": resumed.params, "target": resumed.target},
        HERE / "expected.pt",
    )


def main() -> None:
    check_portable()
    if sys.argv[1:2] == ["--expected-only"]:
        expected_only()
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
