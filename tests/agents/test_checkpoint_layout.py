"""A DQN checkpoint written by the previous version (fields listed by hand) still loads and
resumes to the numbers that version produced without the interruption.

The fixture (tests/data/dqn_checkpoint_v1) was made at commit 866fcf4 by its
``make_fixture.py``: a run interrupted after 137 steps, and the same run uninterrupted.
The checkpoint was written at an AVX-512 CPU's native level. ``expected.pt`` was the old
code's own resumption of it at the portable level (``lander.numerics``); since the kernels
of ``agents/kernels.py`` changed the numbers (once, on purpose) it is today's code's
(``make_fixture.py --expected-only``), which a run must match bit for bit.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import torch

from agents.dqn import CHECKPOINT_FIELDS, DQNTrainer
from lander.config import BEFORE_THESIS_DEFINITIONS

from .fixture_sets import rows_mismatch

FIXTURE = Path(__file__).parents[1] / "data" / "dqn_checkpoint_v1"


def _mismatch(trainer: DQNTrainer, expected: dict) -> str | None:
    if (rows := rows_mismatch(trainer, expected["rows"])) is not None:
        return rows
    for what in ("params", "target"):
        mine = [t.detach() for t in getattr(trainer, what)]
        if len(mine) != len(expected[what]) or not all(
            torch.equal(a, b) for a, b in zip(mine, expected[what], strict=False)
        ):
            return f"{what} differ"
    return None


def test_an_old_checkpoint_resumes_to_the_old_numbers(tmp_path):
    shutil.copy(FIXTURE / "checkpoint.pt", tmp_path / "checkpoint.pt")
    trainer = DQNTrainer.load_checkpoint(tmp_path)
    assert trainer.global_step == 137 and trainer.seeds == [1, 2]
    assert trainer.config.hidden == (8, 6) and trainer.env_config.tmax_xy_n == 7000.0
    assert trainer.run()
    expected = torch.load(FIXTURE / "expected.pt", weights_only=True)
    assert (why := _mismatch(trainer, expected)) is None, why


def test_a_checkpoint_is_written_in_the_old_layout(tmp_path):
    old = torch.load(FIXTURE / "checkpoint.pt", weights_only=True)
    trainer = DQNTrainer.load_checkpoint(FIXTURE)
    trainer.save_checkpoint(tmp_path)
    new = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert list(new) == list(old)  # same keys, same order
    assert set(CHECKPOINT_FIELDS) < set(new)
    for key in ("config", "seeds", "n_episodes", "global_step", "diverged"):
        assert new[key] == old[key], key
    # The environment gains the fields of scheme 4, at the values of the old definitions.
    assert new["env_config"] == {**old["env_config"], **BEFORE_THESIS_DEFINITIONS}
    assert new["rows"] == old["rows"] and new["explore_rngs"] == old["explore_rngs"]
    assert new["optimizer"]["state"].keys() == old["optimizer"]["state"].keys()
    assert torch.equal(new["obs"], old["obs"])
