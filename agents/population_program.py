"""One batched program of a population: the networks, replay rings and RMSprop of some slots.

A *slot* is one seed of one member. A :class:`Program` holds the slots that share one
network shape (padded to it, or all of that shape) in batched tensors, in the order of
their minibatch sizes, and does for them what :class:`agents.dqn.DQNTrainer` does for its
seeds: epsilon-greedy's greedy actions, storing transitions, one minibatch update per slot
and the target copies, each slot with its own hyperparameters.

Exactness on the CPU. Every slot draws the indices DQNTrainer would draw. With
``per_run=True`` (the CPU's path) the slots are ordered by their minibatch rows
(``batch_size + k_demo``) and each run of slots with the same rows is updated on its own,
on exactly its rows, with DQNTrainer's operations: the GEMMs and reductions see the shapes
DQNTrainer gives them (a padded row would change the order in which a weight gradient
sums over rows), so a slot whose layer sizes are the program's trains bit for bit as
DQNTrainer trains it, and no padded row is computed. With ``per_run=False`` one update
covers every slot on ``rows`` rows, padded rows left out of each slot's mean (the fixed
shapes an accelerator wants; equal to a tolerance). RMSprop is written out with per-slot
learning rates and constants in the arithmetic of ``torch.optim.RMSprop``: aten's
``addcmul`` and ``addcdiv`` apply their constant to the first factor
(``self + (value * t1) * t2``, fused; ``self + (value * t1) / t2``), so the per-slot
constants multiply the gradient first.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from agents.config import DQNConfig
from agents.dqn import SeedStreams
from agents.qnet import Params, forward, init_params
from agents.replay import DemoMemory

#: A run of program positions [start, stop) whose slots use ``n`` rows of the minibatch.
RowRun = tuple[int, int, int]


@dataclass
class Slot:
    """One seed of one member."""

    index: int
    """Position in the population (the vector environment's row)."""
    member: int
    seed: int
    config: DQNConfig
    streams: SeedStreams

    @property
    def rows(self) -> int:
        return self.config.batch_size + self.config.k_demo


def _column(values: Sequence[float], device: torch.device, dims: int = 3) -> torch.Tensor:
    """Per-slot constants as a float32 tensor broadcasting over (slot, ...)."""
    return torch.tensor(list(values), dtype=torch.float32, device=device).view(
        -1, *[1] * (dims - 1)
    )


class Program:
    """Batched networks, replay rings and optimiser state of some slots (module docstring).

    Args:
        slots: the slots, any order (the program orders them by minibatch rows).
        hidden: the program's hidden widths; every slot's are at most these.
        rows: minibatch rows (at least every slot's ``batch_size + k_demo``).
        capacity: replay ring length (at least every slot's ``replay_capacity``).
        obs_dim, n_actions: the environment's.
        device: where the tensors live.
        per_run: update each run of slots with equal row counts on its own, on exactly its
            rows (the CPU's path: bitwise DQNTrainer, no padded rows computed); False:
            one update of every live slot on ``rows`` rows, padded rows masked (the
            fixed shapes an accelerator wants).
    """

    def __init__(
        self,
        slots: Sequence[Slot],
        hidden: tuple[int, ...],
        rows: int,
        capacity: int,
        obs_dim: int,
        n_actions: int,
        device: torch.device,
        per_run: bool,
    ) -> None:
        self.slots = sorted(slots, key=lambda s: (s.rows, s.index))
        self.hidden, self.rows, self.capacity = hidden, rows, capacity
        self.device, self.per_run = device, per_run
        self.sizes = [obs_dim, *hidden, n_actions]
        self.live = list(range(len(self.slots)))  # positions whose networks still train
        self.params = [p.requires_grad_() for p in self._embed_initial_weights()]
        self.target = [p.detach().clone() for p in self.params]
        self.square_avg = [torch.zeros_like(p) for p in self.params]
        self.final: dict[int, Params] = {}  # position -> weights when it stopped training
        n = len(self.slots)
        self.obs = torch.zeros((n, capacity, obs_dim), device=device)
        self.action = torch.zeros((n, capacity), dtype=torch.long, device=device)
        self.reward = torch.zeros((n, capacity), device=device)
        self.next_obs = torch.zeros((n, capacity, obs_dim), device=device)
        self.done = torch.zeros((n, capacity), device=device)
        self.relayout()

    # ------------------------------------------------------------- layout

    def _embed_initial_weights(self) -> Params:
        """Each slot's weights drawn as DQNTrainer draws them, zero-padded to the program."""
        n = len(self.slots)
        padded = []
        for n_in, n_out in zip(self.sizes[:-1], self.sizes[1:], strict=True):
            padded.append(torch.zeros((n, n_in, n_out)))
            padded.append(torch.zeros((n, 1, n_out)))
        for j, slot in enumerate(self.slots):
            own = [self.sizes[0], *slot.config.hidden, self.sizes[-1]]
            for full, w in zip(padded, init_params(own, [slot.streams.init]), strict=True):
                full[j, : w.shape[1], : w.shape[2]] = w[0]
        return [p.to(self.device) for p in padded]

    def relayout(self) -> None:
        """Per-live-slot constants, row runs and row masks (after construction or a drop)."""
        cs = [self.slots[j].config for j in self.live]
        dev = self.device
        self.live_index = [self.slots[j].index for j in self.live]
        self.memory_rows = torch.tensor(self.live, dtype=torch.long, device=dev)[:, None]
        self.alpha = _column([c.rms_alpha for c in cs], dev)
        self.one_minus_alpha = _column([1 - c.rms_alpha for c in cs], dev)
        self.rms_eps = _column([c.rms_eps for c in cs], dev)
        self.neg_lr = _column([-c.lr for c in cs], dev)
        self.gamma = _column([c.gamma for c in cs], dev, dims=2)
        self.own_rows = [c.batch_size + c.k_demo for c in cs]
        self.n_rows = _column(self.own_rows, dev, dims=1)
        row = torch.arange(self.rows, device=dev)[None, :]
        batch = torch.tensor([c.batch_size for c in cs], device=dev)[:, None]
        self.pad_row = row >= torch.tensor(self.own_rows, device=dev)[:, None]
        self.demo_row = (row >= batch) & ~self.pad_row
        self.any_demos = any(c.k_demo > 0 for c in cs)
        self.runs: list[RowRun] = []  # positions with equal rows (members whole)
        self.member_runs: list[tuple[int, int, DQNConfig]] = []  # one member's positions
        for k, (j, n) in enumerate(zip(self.live, self.own_rows, strict=True)):
            if self.runs and self.runs[-1][2] == n:
                self.runs[-1] = (self.runs[-1][0], k + 1, n)
            else:
                self.runs.append((k, k + 1, n))
            c = self.slots[j].config
            if self.member_runs and self.slots[self.live[k - 1]].member == self.slots[j].member:
                self.member_runs[-1] = (self.member_runs[-1][0], k + 1, c)
            else:
                self.member_runs.append((k, k + 1, c))

    def drop(self, positions: Sequence[int]) -> None:
        """Stop computing these live positions (their weights are kept as they are)."""
        gone = set(positions)
        keep = [k for k, j in enumerate(self.live) if j not in gone]
        for k, j in enumerate(self.live):
            if j in gone:
                self.final[j] = [p.detach()[k].clone() for p in self.params]
        index = torch.tensor(keep, dtype=torch.long, device=self.device)
        self.params = [p.detach()[index].requires_grad_() for p in self.params]
        self.target = [t[index] for t in self.target]
        self.square_avg = [s[index] for s in self.square_avg]
        self.live = [self.live[k] for k in keep]
        self.relayout()

    def weights_of(self, position: int) -> Params:
        """A slot's weights unpadded to its own layer sizes, on the CPU, batch of one."""
        if position in self.final:
            full = self.final[position]
        else:
            k = self.live.index(position)
            full = [p[k] for p in self.params]
        own = [self.sizes[0], *self.slots[position].config.hidden, self.sizes[-1]]
        out = []
        for layer, (n_in, n_out) in enumerate(itertools.pairwise(own)):
            out.append(full[2 * layer][:n_in, :n_out].detach().cpu().clone()[None])
            out.append(full[2 * layer + 1][:, :n_out].detach().cpu().clone()[None])
        return out

    # ---------------------------------------------------------------- steps

    def greedy(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions of the live slots for the population's observations."""
        x = torch.from_numpy(obs[self.live_index]).to(self.device)[:, None, :]
        with torch.no_grad():
            q = forward(self.params, x)
        return q[:, 0].argmax(dim=1).cpu().numpy()

    def store(
        self,
        step: int,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        done: np.ndarray,
    ) -> None:
        """The live slots' transitions of environment step ``step`` (0-based), each slot at
        its own ring position (every slot wraps at its own capacity)."""
        if not self.live:
            return
        at = self.live_index
        caps = np.array([self.slots[j].config.replay_capacity for j in self.live], dtype=np.int64)
        pos = torch.from_numpy(step % caps).to(self.device)
        r, dev = self.memory_rows[:, 0], self.device
        self.obs[r, pos] = torch.from_numpy(obs[at]).to(dev)
        self.action[r, pos] = torch.from_numpy(action[at]).to(dev)
        self.reward[r, pos] = torch.from_numpy(reward[at].astype(np.float32)).to(dev)
        self.next_obs[r, pos] = torch.from_numpy(next_obs[at]).to(dev)
        self.done[r, pos] = torch.from_numpy(done[at].astype(np.float32)).to(dev)

    def update(
        self, steps_done: int, active: Sequence[bool], demos: DemoMemory | None
    ) -> tuple[list[int], list[tuple[int, float]]]:
        """One minibatch update of every live slot whose memory holds a minibatch.

        Args:
            steps_done: transitions stored so far.
            active: by population index, whether a slot still trains.
            demos: the demonstration memory (when a member has ``k_demo > 0``).

        Returns:
            The population indices that diverged in this update, and (index, loss) of
            every slot that was updated.
        """
        cs = [self.slots[j].config for j in self.live]
        started = [steps_done >= max(c.batch_size, 1) for c in cs]
        if not any(started):
            return [], []
        rep_index = np.zeros((len(cs), self.rows), dtype=np.int64)
        demo_index = np.zeros((len(cs), self.rows), dtype=np.int64)
        for k, (j, c) in enumerate(zip(self.live, cs, strict=True)):
            if not started[k]:
                continue
            rng = self.slots[j].streams.sample
            size = min(steps_done, c.replay_capacity)
            rep_index[k, : c.batch_size] = rng.integers(0, size, c.batch_size)
            if c.k_demo > 0:
                assert demos is not None
                demo_index[k, c.batch_size : c.batch_size + c.k_demo] = rng.integers(
                    0, demos.size, c.k_demo
                )
        update = [False] * len(cs)
        diverged: list[int] = []
        losses: list[tuple[int, float]] = []
        for start, stop, n in self.runs if self.per_run else [(0, len(cs), self.rows)]:
            if not any(started[start:stop]):
                continue
            batch = self._gather(start, stop, rep_index[start:stop, :n], demo_index, demos)
            params = [p.detach()[start:stop].requires_grad_() for p in self.params]
            per, finite = self._td_loss(params, start, stop, batch)
            for k, ok in enumerate(finite.tolist(), start):
                index = self.slots[self.live[k]].index
                update[k] = active[index] and started[k]
                if update[k] and not ok:
                    diverged.append(index)
                    update[k] = False
            keep = torch.tensor(update[start:stop], device=self.device)
            loss = torch.where(keep, per, torch.zeros_like(per)).sum()
            grads = list(torch.autograd.grad(loss, params))
            values = per.detach().tolist()
            losses += [
                (self.slots[self.live[k]].index, values[k - start])
                for k in range(start, stop)
                if update[k]
            ]
            if self.per_run:
                self._rmsprop_members(start, stop, grads, update)
            else:
                self._rmsprop(grads, keep, all(update))
        return diverged, losses

    def _td_loss(
        self, params: Params, start: int, stop: int, batch: tuple[torch.Tensor, ...]
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-slot mean squared TD error (Eq. 2.10) over each slot's own rows, and
        per-slot finiteness: DQNTrainer.td_loss with per-slot gamma."""
        obs, action, reward, next_obs, done = batch
        q = forward(params, obs)
        q_sa = q.gather(2, action[:, :, None])[:, :, 0]
        with torch.no_grad():
            q_next = forward([t[start:stop] for t in self.target], next_obs).amax(dim=2)
            y = reward + self.gamma[start:stop] * (1.0 - done) * q_next
        td = y - q_sa
        if self.per_run:  # every row is the slots' own: DQNTrainer's arithmetic
            per_slot = (td * td).mean(dim=1)
            q_ok = torch.isfinite(q.detach()).all(dim=2).all(dim=1)
        else:
            pad = self.pad_row[start:stop]
            per_slot = torch.where(pad, 0.0, td * td).sum(dim=1) / self.n_rows[start:stop]
            q_ok = (torch.isfinite(q.detach()).all(dim=2) | pad).all(dim=1)
        return per_slot, torch.isfinite(per_slot) & q_ok

    def _gather(
        self,
        start: int,
        stop: int,
        rep_index: np.ndarray,
        demo_index: np.ndarray,
        demos: DemoMemory | None,
    ) -> tuple[torch.Tensor, ...]:
        """Live positions [start, stop)'s minibatches: replay rows, then demonstrations."""
        n = rep_index.shape[1]
        r = self.memory_rows[start:stop]
        index = torch.from_numpy(np.ascontiguousarray(rep_index)).to(self.device)
        fields = (self.obs, self.action, self.reward, self.next_obs, self.done)
        batch = tuple(f[r, index] for f in fields)
        if not self.any_demos:
            return batch
        assert demos is not None
        d_index = torch.from_numpy(np.ascontiguousarray(demo_index[start:stop, :n]))
        d_index = d_index.to(self.device)
        demo_row = self.demo_row[start:stop, :n]
        d_fields = (demos.obs, demos.action, demos.reward, demos.next_obs, demos.done)
        out = []
        for x, d in zip(batch, d_fields, strict=True):
            row = demo_row if x.dim() == 2 else demo_row[:, :, None]
            out.append(torch.where(row, d[d_index], x))
        return tuple(out)

    def _rmsprop_members(
        self, start: int, stop: int, grads: list[torch.Tensor], update: list[bool]
    ) -> None:
        """torch.optim.RMSprop's step, member by member (their own lr, alpha and eps), on
        the live positions [start, stop) whose gradients ``grads`` are."""
        for a, b, c in self.member_runs:
            if a < start or b > stop or not any(update[a:b]):
                continue  # another run's, or not learning yet: DQNTrainer takes no step
            gs = [g[a - start : b - start] for g in grads]
            if not all(update[a:b]):  # diverged seeds stay exactly as they are
                off = torch.tensor([not u for u in update[a:b]], device=self.device)
                gs = [torch.where(off.view(-1, *[1] * (g.dim() - 1)), 0.0, g) for g in gs]
            with torch.no_grad():
                for p, g, sq in zip(self.params, gs, self.square_avg, strict=True):
                    square_avg = sq[a:b]
                    square_avg.mul_(c.rms_alpha).addcmul_(g, g, value=1 - c.rms_alpha)
                    avg = square_avg.sqrt().add_(c.rms_eps)
                    p.detach()[a:b].addcdiv_(g, avg, value=-c.lr)

    def _rmsprop(self, grads: list[torch.Tensor], mask: torch.Tensor, everyone: bool) -> None:
        """torch.optim.RMSprop's step with per-slot lr, alpha and eps; slots outside
        ``mask`` keep their weights and their squared-gradient averages exactly."""
        alpha, one_minus, eps, neg_lr = self.alpha, self.one_minus_alpha, self.rms_eps, self.neg_lr
        if not everyone:
            m = mask[:, None, None]
            alpha = torch.where(m, alpha, torch.ones_like(alpha))
            one_minus = torch.where(m, one_minus, torch.zeros_like(one_minus))
            grads = [torch.where(m, g, torch.zeros_like(g)) for g in grads]
        with torch.no_grad():
            for p, g, sq in zip(self.params, grads, self.square_avg, strict=True):
                sq.mul_(alpha).addcmul_(one_minus * g, g)
                avg = sq.sqrt().add_(eps)
                p.addcdiv_(neg_lr * g, avg)

    def sync_targets(self, steps_done: int) -> None:
        """Copy online to target networks for the slots whose C divides ``steps_done``."""
        due = [
            k
            for k, j in enumerate(self.live)
            if steps_done % self.slots[j].config.target_sync_steps == 0
        ]
        if len(due) == len(self.live):
            self.target = [p.detach().clone() for p in self.params]
        elif due:
            index = torch.tensor(due, dtype=torch.long, device=self.device)
            for t, p in zip(self.target, self.params, strict=True):
                t[index] = p.detach()[index]


__all__ = ["Program", "RowRun", "Slot"]
