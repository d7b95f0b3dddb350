"""Make the DQN regression fixture of tests/agents/test_dqn_fast.py.

Run from the repository root at commit 3578ef2 (before issue 17's speed-up of the DQN
step): ``python tests/data/dqn_regression_v1/make_fixture.py``. For every case of
:data:`CASES` it trains K = 3 seeds on one torch thread and writes to ``expected.json``
the episode rows and a SHA-256 of the final online and target networks and of the
optimiser's state, so that the faster code can be held to the old numbers bit for bit.
It also writes

- ``demos.npz``: the demonstrations the ``demos`` cases train with;
- ``checkpoint.pt``: the ``mid`` case interrupted after :data:`STOP_AT` steps, written by
  the old code (a resumed run must end with the ``mid`` case's numbers).

The numbers are those of the portable arithmetic level (``lander.numerics``), which the
suite runs at: in the old checkout, with today's ``lander``, ``lander numerics -- python
tests/data/dqn_regression_v1/make_fixture.py`` (it refuses otherwise; the script puts the
checkout it lies in first on ``sys.path``). ``--expected-only``
keeps the committed ``demos.npz`` and ``checkpoint.pt`` and writes ``expected.json`` alone:
every case trained again, and ``mid-resumed``, the committed checkpoint resumed (the
checkpoint was written at an AVX-512 Xeon's own kernels, so its resumption is not ``mid``).
The committed ``expected.json`` was made so on an AVX2 AMD EPYC, whose own kernels are the
portable level's (before the level existed: then named ``expected.avx2-amd-epyc.json``).
The code of 3578ef2 run at the portable level on an AMD EPYC of family 26 with
AVX-512 (2026-12-24) wrote the same numbers bit for bit.

Rebased once since: the kernels of ``agents/kernels.py`` (numpy's products and tanh on the
CPU) change the numbers on purpose, so ``expected.json`` was made again with
``--expected-only`` by today's code, in its own checkout (``lander numerics -- python
tests/data/dqn_regression_v1/make_fixture.py --expected-only``), on that AMD EPYC.
``demos.npz`` and ``checkpoint.pt`` are still 3578ef2's.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import sys
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import torch

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[2]
sys.path.insert(0, str(ROOT))

from agents.config import DQNConfig, get_preset  # noqa: E402
from agents.dqn import DQNTrainer  # noqa: E402
from lander.config import EnvConfig, make_config  # noqa: E402
from lander.demo_file import (  # noqa: E402
    Demonstrations,
    load_demonstrations,
    metadata_for,
    save_demonstrations,
)
from lander.vector import PoweredDescentVectorEnv  # noqa: E402

SEEDS = [0, 1, 2]
STOP_AT = 137
SMALL = {
    "hidden": [16, 12],
    "lr": 1e-3,
    "target_sync_steps": 10,
    "eps_start": 0.5,
    "eps_decay_episodes": 4,
    "gamma": 0.9,
    "batch_size": 8,
    "replay_capacity": 300,
}
#: name -> (agent config, env overrides of "nominal", episodes, seed whose output layer
#: is set to inf before training (a diverging seed), or None).
CASES: dict[str, tuple[dict[str, Any], dict[str, Any], int, int | None]] = {
    "small": (SMALL, {"max_steps": 120}, 3, None),
    "demos": (
        {**SMALL, "k_demo": 3, "bootstrap_truncation": False},
        {"max_steps": 120},
        3,
        None,
    ),
    "demos-only": ({**SMALL, "batch_size": 0, "k_demo": 6}, {"max_steps": 80}, 2, None),
    "diverged": (SMALL, {"max_steps": 120}, 3, 1),
    "mid": (
        {**SMALL, "hidden": [40, 30, 50], "batch_size": 32, "target_sync_steps": 25},
        {"max_steps": 150, "tmax_xy_n": 11_000.0},
        2,
        None,
    ),
    "preset": (
        {**get_preset("reward-optimised").to_dict(), "replay_capacity": 500},
        {"max_steps": 100, "tmax_xy_n": 11_000.0},
        3,
        None,
    ),
}


def digest(tensors: list[torch.Tensor]) -> str:
    """SHA-256 of the tensors' shapes, dtypes and bytes, in order."""
    h = hashlib.sha256()
    for t in tensors:
        t = t.detach().cpu().contiguous()
        h.update(f"{tuple(t.shape)}{t.dtype}".encode())
        h.update(t.numpy().tobytes())
    return h.hexdigest()


def optimizer_tensors(trainer: DQNTrainer) -> list[torch.Tensor]:
    state = trainer.optimizer.state_dict()["state"]
    return [v for i in sorted(state) for _, v in sorted(state[i].items()) if torch.is_tensor(v)]


def fingerprint(trainer: DQNTrainer) -> dict[str, Any]:
    return {
        "rows": trainer.rows,
        "global_step": trainer.global_step,
        "diverged": {str(k): v for k, v in trainer.diverged.items()},
        "params": digest(list(trainer.params)),
        "target": digest(list(trainer.target)),
        "optimizer": digest(optimizer_tensors(trainer)),
    }


def make_demos(config: EnvConfig, n_steps: int = 100) -> Demonstrations:
    """Transitions of a fixed random action sequence, as the agent would store them."""
    env = PoweredDescentVectorEnv(1, config=config)
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    rows = []
    for _ in range(n_steps):
        a = rng.integers(env.actions.n, size=1)
        nxt, r, term, _, info = env.step(a)
        rows.append((obs[0], a[0], r[0], info["final_obs"][0], term[0]))
        obs = nxt
    o, a, r, n, t = (np.array(x) for x in zip(*rows, strict=True))
    return Demonstrations(o, a, r, n, t, metadata_for(config))


def make_trainer(name: str, demos: Demonstrations | None) -> DQNTrainer:
    agent, env, episodes, diverging = CASES[name]
    config = DQNConfig.from_dict(agent)
    trainer = DQNTrainer(
        config,
        make_config("nominal", **env),
        SEEDS,
        episodes,
        demos if config.k_demo else None,
    )
    if diverging is not None:
        with torch.no_grad():
            trainer.params[-2][diverging] = float("inf")
    return trainer


def resumed_mid() -> dict[str, Any]:
    """The committed ``checkpoint.pt`` resumed to the end of the ``mid`` case."""
    with tempfile.TemporaryDirectory() as folder:
        shutil.copy(HERE / "checkpoint.pt", Path(folder) / "checkpoint.pt")
        trainer = DQNTrainer.load_checkpoint(Path(folder))
        assert trainer.global_step == STOP_AT and trainer.run()
        return fingerprint(trainer)


def check_portable() -> None:
    """Refuse to make numbers at another level than the suite's."""
    if os.environ.get("NPY_ENABLE_CPU_FEATURES") != "X86_V3":
        raise SystemExit("run at the portable level: lander numerics -- python " + __file__)


def expected_only() -> None:
    torch.set_num_threads(1)
    demos = load_demonstrations(HERE / "demos.npz")
    expected: dict[str, Any] = {}
    for case in CASES:
        trainer = make_trainer(case, demos)
        trainer.run()
        expected[case] = fingerprint(trainer)
    expected["mid-resumed"] = resumed_mid()
    meta = {"torch": torch.__version__, "cpu": torch.backends.cpu.get_cpu_capability()}
    out = HERE / "expected.json"
    out.write_text(json.dumps({"made_with": meta, **expected}, indent=1))


def main() -> None:
    check_portable()
    if sys.argv[1:2] == ["--expected-only"]:
        expected_only()
        return
    torch.set_num_threads(1)
    demo_env = make_config("nominal", max_steps=120)
    save_demonstrations(HERE / "demos.npz", make_demos(demo_env), demo_env)
    demos = load_demonstrations(HERE / "demos.npz")
    expected = {}
    for name in CASES:
        trainer = make_trainer(name, demos)
        trainer.run()
        expected[name] = fingerprint(trainer)
    interrupted = make_trainer("mid", demos)
    interrupted.run(max_steps=STOP_AT)
    interrupted.save_checkpoint(HERE)
    meta = {"torch": torch.__version__, "cpu": torch.backends.cpu.get_cpu_capability()}
    (HERE / "expected.json").write_text(json.dumps({"made_with": meta, **expected}, indent=1))


if __name__ == "__main__":
    main()
