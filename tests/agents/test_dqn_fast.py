"""The DQN step trains to the fixture's numbers bit for bit.

The fixture (tests/data/dqn_regression_v1) was made at commit 3578ef2 by its
``make_fixture.py``, before issue 17 made the step faster: episode rows and hashes of the
final networks and optimiser state for several cases, and a checkpoint that code wrote.
Issue 17's hand-written step matched it bit for bit. The kernels of ``agents/kernels.py``
(numpy's products and tanh) changed the numbers on purpose, once: ``expected.json`` was
rebased then (``make_fixture.py --expected-only``, today's code), so it now holds that
code's numbers at the portable arithmetic level (``lander.numerics``), which the suite runs
at on any x86-64 CPU with AVX2. The checkpoint is still the one the code of 3578ef2 wrote.
"""

from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path
from types import ModuleType

import pandas as pd
import pytest
import torch

from agents.config import DQNConfig
from agents.dqn import DQNTrainer, curve_frame
from agents.qnet import forward
from agents.replay import Batch
from lander.config import make_config
from lander.demo_file import load_demonstrations

from .fixture_sets import rows_mismatch
from .test_dqn import ENV, SMALL

FIXTURE = Path(__file__).parents[1] / "data" / "dqn_regression_v1"
#: The old code's numbers at the portable level.
EXPECTED = json.loads((FIXTURE / "expected.json").read_text())


def _maker() -> ModuleType:
    spec = importlib.util.spec_from_file_location("make_fixture", FIXTURE / "make_fixture.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


MAKER = _maker()


def _mismatch(trainer: DQNTrainer, want: dict) -> str | None:
    """Why ``trainer`` ended otherwise than ``want``, or None when it matches bit for bit."""
    if (rows := rows_mismatch(trainer, want["rows"])) is not None:
        return rows
    got = MAKER.fingerprint(trainer)
    keys = ("global_step", "diverged", "params", "target", "optimizer")
    differ = [key for key in keys if got[key] != want[key]]
    return f"differs in {differ}" if differ else None


def assert_same_as_fixture(trainer: DQNTrainer, name: str) -> None:
    """The run matches the old code's ``name`` case bit for bit."""
    assert (why := _mismatch(trainer, EXPECTED[name])) is None, f"{name}: {why}"


@pytest.mark.parametrize("name", list(MAKER.CASES))
def test_training_gives_the_numbers_of_the_code_before_the_speed_up(name):
    trainer = MAKER.make_trainer(name, load_demonstrations(FIXTURE / "demos.npz"))
    assert trainer.run()
    assert_same_as_fixture(trainer, name)


def test_a_checkpoint_of_the_code_before_resumes_to_its_numbers(tmp_path):
    shutil.copy(FIXTURE / "checkpoint.pt", tmp_path / "checkpoint.pt")
    trainer = DQNTrainer.load_checkpoint(tmp_path)
    assert trainer.global_step == MAKER.STOP_AT
    assert trainer.run()
    # The checkpoint was written at another CPU's native level, so its resumption is not
    # the straight run ("mid") but the old code's own resumption of it ("mid-resumed").
    assert_same_as_fixture(trainer, "mid-resumed")


# ------------------------------------------------------------------ the reference update


class AutogradTrainer(DQNTrainer):
    """The update as it was before issue 17: autograd and ``torch.optim.RMSprop.step``, on
    leaf tensors of its own, copied into the trainer's networks after every step."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.leaves = [p.detach().clone().requires_grad_() for p in self.params]
        group = self.optimizer.param_groups[0]
        self.reference = torch.optim.RMSprop(
            self.leaves, lr=group["lr"], alpha=group["alpha"], eps=group["eps"]
        )

    def update(self):
        batch = self.sample_batch()
        q = forward(self.leaves, batch.obs)
        q_sa = q.gather(2, batch.action[:, :, None])[:, :, 0]
        with torch.no_grad():
            q_next = forward(self.target, batch.next_obs).amax(dim=2)
            y = batch.reward + self.config.gamma * (1.0 - batch.done) * q_next
        td = y - q_sa
        per_seed = (td * td).mean(dim=1)
        finite = torch.isfinite(per_seed) & torch.isfinite(q.detach()).all(dim=2).all(dim=1)
        for i, ok in enumerate(finite.tolist()):
            if self.active[i] and not ok:
                self.active[i] = False
                self.diverged[self.seeds[i]] = self.episode_count[i] + 1
        active = torch.tensor(self.active)
        loss = torch.where(active, per_seed, torch.zeros_like(per_seed)).sum()
        self.reference.zero_grad(set_to_none=False)
        loss.backward()
        for p in self.leaves:
            assert p.grad is not None
            p.grad[~active] = 0.0
        self.reference.param_groups[0].update(
            {k: self.optimizer.param_groups[0][k] for k in ("lr", "alpha", "eps")}
        )
        self.reference.step()
        with torch.no_grad():
            for p, leaf in zip(self.params, self.leaves, strict=True):
                p.copy_(leaf)
        values = per_seed.detach().tolist()
        for i in range(len(self.seeds)):
            if self.active[i]:
                self._loss_sum[i] += values[i]
                self._updates[i] += 1


ODD = DQNConfig(
    hidden=(7, 13, 3),
    lr=3e-3,
    target_sync_steps=7,
    eps_start=0.6,
    eps_decay_episodes=3,
    gamma=0.93,
    batch_size=5,
    k_demo=2,
    replay_capacity=150,
)
ODD_ENV = make_config("nominal", max_steps=60)


def _in_flight_changes(trainer: DQNTrainer, networks: list[list[torch.Tensor]]) -> None:
    """A new learning rate (as a population member gets) and seed 5 diverging."""
    trainer.optimizer.param_groups[0]["lr"] = 7e-3
    with torch.no_grad():
        for params in networks:
            params[-2][1] = float("inf")


def test_the_update_is_autograds_and_torch_rmsprops_bit_for_bit(demo_file):
    """Odd layer sizes, demonstrations, a seed stopped in flight (its gradient masked from
    then on) and the learning rate changed in flight."""
    demos = load_demonstrations(demo_file)
    fast = DQNTrainer(ODD, ODD_ENV, [4, 5, 6], 3, demos)
    reference = AutogradTrainer(ODD, ODD_ENV, [4, 5, 6], 3, demos)
    fast.run(max_steps=70)
    reference.run(max_steps=70)
    _in_flight_changes(fast, [fast.params])
    _in_flight_changes(reference, [reference.params, reference.leaves])
    assert fast.run() and reference.run()
    assert fast.diverged == {5: 2}
    pd.testing.assert_frame_equal(
        curve_frame(fast.rows), curve_frame(reference.rows), check_exact=True
    )
    assert reference.diverged == fast.diverged
    for mine, theirs in zip(fast.params, reference.leaves, strict=True):
        assert torch.equal(mine, theirs.detach())
    for mine, theirs in zip(
        fast.optimizer.state_dict()["state"].values(),
        reference.reference.state_dict()["state"].values(),
        strict=True,
    ):
        assert torch.equal(mine["square_avg"], theirs["square_avg"])
        assert torch.equal(mine["step"], theirs["step"])


@pytest.mark.parametrize("bad", [float("nan"), float("-inf"), float("inf")])
def test_a_non_finite_q_value_is_found_though_no_sampled_action_has_it(bad):
    trainer = DQNTrainer(SMALL, ENV, [0, 1, 2], 1)
    with torch.no_grad():
        trainer.params[-1][1, 0, 5] = bad  # seed 1's output bias of action 5
    batch = Batch(
        torch.randn(3, 4, 5),
        torch.zeros(3, 4, dtype=torch.long),  # action 0 only
        torch.ones(3, 4),
        torch.randn(3, 4, 5),
        torch.zeros(3, 4),
    )
    per_seed, finite = trainer.td_loss(batch)
    assert torch.isfinite(per_seed).all()
    assert finite.tolist() == [True, False, True]


def test_a_checkpoint_written_before_learning_starts_resumes_bit_for_bit(tmp_path):
    straight = DQNTrainer(SMALL, ODD_ENV, [1, 2], 2)
    straight.run()
    early = DQNTrainer(SMALL, ODD_ENV, [1, 2], 2)
    early.run(max_steps=SMALL.batch_size - 3, checkpoint_dir=tmp_path)
    assert early.optimizer.state_dict()["state"] == {}
    resumed = DQNTrainer.load_checkpoint(tmp_path)
    assert resumed.run()
    pd.testing.assert_frame_equal(
        curve_frame(straight.rows), curve_frame(resumed.rows), check_exact=True
    )
    for a, b in zip(straight.params, resumed.params, strict=True):
        assert torch.equal(a, b)


def test_a_checkpoint_holds_torchs_rmsprop_state_and_resumes_bit_for_bit(tmp_path, demo_file):
    """A run that never touches its optimiser writes the optimiser's state in the layout of
    torch's RMSprop itself (making torch's optimiser would cost a fresh worker ~1.5 s): the
    same state_dict as the reference's real RMSprop after the same steps, and a run
    resumed from it ends as the straight run does."""
    demos = load_demonstrations(demo_file)
    fast = DQNTrainer(ODD, ODD_ENV, [4, 5, 6], 3, demos)
    reference = AutogradTrainer(ODD, ODD_ENV, [4, 5, 6], 3, demos)
    fast.run(max_steps=70, checkpoint_dir=tmp_path)
    reference.run(max_steps=70)
    written = torch.load(tmp_path / "checkpoint.pt", weights_only=True)["optimizer"]
    torchs = reference.reference.state_dict()
    assert written["param_groups"] == torchs["param_groups"]
    assert written["state"].keys() == torchs["state"].keys()
    for mine, theirs in zip(written["state"].values(), torchs["state"].values(), strict=True):
        assert mine.keys() == theirs.keys()
        assert all(torch.equal(mine[k], theirs[k]) for k in theirs)
    resumed = DQNTrainer.load_checkpoint(tmp_path, demos=demos)
    assert fast.run() and resumed.run()
    pd.testing.assert_frame_equal(
        curve_frame(fast.rows), curve_frame(resumed.rows), check_exact=True
    )
    for a, b in zip(fast.params, resumed.params, strict=True):
        assert torch.equal(a, b)
