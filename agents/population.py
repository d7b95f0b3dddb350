"""Populations: P trials x K seeds of DQN trained as one batched program (issue 17).

A population is a list of :class:`Member` (one trial each: a :class:`DQNConfig` and its
seeds). Every (member, seed) pair is one *slot*; all slots step one vector environment
together and their networks live in batched tensors, so one ``baddbmm`` per layer serves
the whole population. Each member keeps its own hyperparameters (learning rate, gamma,
epsilon schedule, target sync interval, batch size, k_demo, replay capacity, layer
sizes, RMSprop constants), and a member's numbers never depend on which other members
share its program:

- ``layout="padded"``: one program, every network zero-padded to :class:`PopulationBounds`
  (pass the search space's upper bounds: with the default, the population's maxima, a
  member's last bits depend on its mates' sizes through summation order). Padded hidden
  units output tanh(0) = 0, their weights get zero gradient and RMSprop keeps them at
  zero, so a padded member computes its own network's function. Members must share the
  depth.
- ``layout="grouped"``: one program per distinct layer-size tuple, no padded units.

Different batch sizes and k_demo: every member draws exactly the indices
:class:`~agents.dqn.DQNTrainer` would draw from its own streams. On the CPU each run of
slots with equal minibatch rows is updated on exactly its rows, so a member whose layer
sizes are its program's trains bit for bit as DQNTrainer trains it alone. With
``fixed_shapes`` (the accelerators' default) every minibatch has the bounds' rows and a
member's padded rows are left out of its loss (the mean over its own rows). Finished
seeds leave the batch on the CPU; :meth:`PopulationTrainer.waste` counts what a
fixed-shape program spends on members that have finished.

The parts: ``population_types`` (members, bounds, waste), ``population_program`` (one
batched program), ``population_checks`` (input errors), ``population_checkpoint``.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from agents import population_checkpoint
from agents.config import AgentConfigError
from agents.dqn import TrainResult, curve_frame, seed_streams
from agents.population_checks import (
    check_depths,
    check_members,
    check_within,
    demo_memory,
    resolve_device,
)
from agents.population_program import Program, Slot
from agents.population_types import (
    LAYOUTS,
    Counts,
    Layout,
    Member,
    PopulationBounds,
    Waste,
    default_bounds,
)
from lander.config import EnvConfig
from lander.core import TERMINAL_KEYS
from lander.demo_file import Demonstrations
from lander.vector import PoweredDescentVectorEnv


class PopulationTrainer:
    """Trains a population of DQN trials as one batched program (module docstring).

    Args:
        members: the trials (at least one).
        env_config: the environment every member trains in.
        n_episodes: training episodes per seed (the same for every member).
        demos: demonstration transitions (required when a member has ``k_demo > 0``).
        bounds: what programs pad to (default: :meth:`PopulationBounds.of` the members).
            Pass the search space's bounds in studies, so that a padded member's numbers
            do not depend on its mates' sizes. ``layout="grouped"`` ignores its ``hidden``.
        layout: ``"padded"`` (one program) or ``"grouped"`` (one per layer-size tuple).
        device: ``"cpu"``, ``"cuda"`` or ``"mps"``; the environments stay on the host.
        fixed_shapes: one update of every slot per step on the bounds' minibatch rows
            (padded rows masked), finished seeds kept in the batch: the shapes never
            change, as an accelerator wants; equal to the default to a tolerance. Default
            (False on the CPU): each run of slots with equal minibatch rows is updated on
            its own rows, bit for bit as DQNTrainer, and finished seeds leave the batch.
    """

    def __init__(
        self,
        members: Sequence[Member],
        env_config: EnvConfig,
        n_episodes: int,
        demos: Demonstrations | None = None,
        *,
        bounds: PopulationBounds | None = None,
        layout: Layout = "padded",
        device: str = "cpu",
        fixed_shapes: bool | None = None,
    ) -> None:
        check_members(members)
        if layout not in LAYOUTS:
            raise AgentConfigError(f"layout = {layout!r}; allowed: {list(LAYOUTS)}")
        if layout == "padded":
            check_depths(members)
        if not (isinstance(n_episodes, int) and n_episodes >= 1):
            raise AgentConfigError(f"n_episodes = {n_episodes!r}; allowed: an integer >= 1")
        for m, member in enumerate(members):
            if member.config.k_demo > 0 and demos is None:
                raise AgentConfigError(
                    f"members[{m}].config.k_demo = {member.config.k_demo} needs a "
                    "demonstration file (--demos FILE)"
                )
        if demos is not None:
            demos.check_compatible(env_config)
        bounds = bounds or default_bounds(members, layout)
        check_within(members, bounds, layout)
        self.members = list(members)
        self.env_config, self.n_episodes = env_config, n_episodes
        self.bounds, self.layout = bounds, layout
        self.device = resolve_device(device)
        self.fixed_shapes = self.device.type != "cpu" if fixed_shapes is None else fixed_shapes
        pairs = [(m, int(seed)) for m, member in enumerate(members) for seed in member.seeds]
        self.slots = [
            Slot(i, m, seed, members[m].config, seed_streams(seed))
            for i, (m, seed) in enumerate(pairs)
        ]
        n = len(self.slots)
        self.env = PoweredDescentVectorEnv(n, config=env_config)
        self.obs, _ = self.env.reset(seed=[s.streams.env_seed for s in self.slots])
        self.n_actions = int(self.env.actions.n)
        self.demos = None if demos is None else demo_memory(demos, self.device)
        self.programs = self._make_programs()
        self._bootstrap = np.array([s.config.bootstrap_truncation for s in self.slots])
        self._slot_member = np.array([s.member for s in self.slots], dtype=np.int64)
        self.global_step = 0
        self.episode_count = [0] * n
        self.active = [True] * n
        self.diverged: dict[int, int] = {}  # slot -> episode during which it diverged
        self.loss_sum = [0.0] * n
        self.updates = [0] * n
        self.rows: list[list[dict[str, Any]]] = [[] for _ in members]
        self.counts = Counts(per_member=[0] * len(members))

    def _make_programs(self) -> list[Program]:
        b = self.bounds

        def program(slots: list[Slot], hidden: tuple[int, ...]) -> Program:
            return Program(
                slots,
                hidden,
                rows=b.batch_size + b.k_demo,
                capacity=b.replay_capacity,
                obs_dim=self.env_config.obs_dim,
                n_actions=self.n_actions,
                device=self.device,
                per_run=not self.fixed_shapes,
            )

        if self.layout == "padded":
            return [program(self.slots, b.hidden)]
        groups: dict[tuple[int, ...], list[Slot]] = {}
        for slot in self.slots:
            groups.setdefault(slot.config.hidden, []).append(slot)
        return [program(slots, hidden) for hidden, slots in groups.items()]

    # ------------------------------------------------------------------ loop

    def member_finished(self, m: int) -> bool:
        return not any(self.active[s.index] for s in self.slots if s.member == m)

    @property
    def finished(self) -> bool:
        return not any(self.active)

    def step(self) -> None:
        """One environment step for every slot, with its update and target copies."""
        self._count_step()
        epsilons = [s.config.epsilon(self.episode_count[s.index]) for s in self.slots]
        actions = np.zeros(len(self.slots), dtype=np.int64)
        for program in self.programs:
            if not program.live:
                continue
            greedy = program.greedy(self.obs)
            for k, j in enumerate(program.live):
                slot = program.slots[j]
                rng = slot.streams.explore
                u, random_action = rng.random(), rng.integers(self.n_actions)
                actions[slot.index] = random_action if u < epsilons[slot.index] else greedy[k]
        next_obs, reward, terminated, truncated, info = self.env.step(actions)
        done = terminated | (truncated & ~self._bootstrap)
        for program in self.programs:
            program.store(self.global_step, self.obs, actions, reward, info["final_obs"], done)
        self.obs = next_obs
        self.global_step += 1
        for program in self.programs:
            if not program.live:
                continue
            diverged, losses = program.update(self.global_step, self.active, self.demos)
            for i in diverged:
                self.active[i] = False
                self.diverged[i] = self.episode_count[i] + 1
            for i, value in losses:
                self.loss_sum[i] += value
                self.updates[i] += 1
            program.sync_targets(self.global_step)
        for t in np.flatnonzero(info["_terminal"]):
            if self.active[t]:
                self._finish_episode(int(t), info["terminal"], epsilons[t])
        if not self.fixed_shapes:
            for program in self.programs:
                gone = [j for j in program.live if not self.active[program.slots[j].index]]
                if gone:
                    program.drop(gone)

    def _count_step(self) -> None:
        c, n = self.counts, len(self.slots)
        active = np.array(self.active, dtype=bool)
        member_active = np.bincount(self._slot_member, weights=active, minlength=len(self.members))
        waiting = member_active == 0
        c.seed_steps += n
        c.after_seed_finished += n - int(active.sum())
        c.after_member_finished += int(waiting[self._slot_member].sum())
        c.computed += sum(len(p.live) for p in self.programs)
        c.per_member = [steps + (not w) for steps, w in zip(c.per_member, waiting, strict=True)]

    def _finish_episode(self, i: int, terminal: dict[str, np.ndarray], epsilon: float) -> None:
        slot = self.slots[i]
        self.episode_count[i] += 1
        row: dict[str, Any] = {
            "seed": slot.seed,
            "episode": self.episode_count[i],
            "return": float(terminal["episode_return"][i]),
            "steps": int(terminal["episode_steps"][i]),
            "epsilon": epsilon,
            "mean_loss": self.loss_sum[i] / self.updates[i] if self.updates[i] else float("nan"),
        }
        for key in TERMINAL_KEYS:
            if key not in ("episode_return", "episode_steps"):
                row[key] = terminal[key][i].item()
        self.rows[slot.member].append(row)
        self.loss_sum[i], self.updates[i] = 0.0, 0
        if self.episode_count[i] >= self.n_episodes:
            self.active[i] = False

    def run(
        self,
        max_steps: int | None = None,
        progress: Callable[[PopulationTrainer, float], None] | None = None,
        progress_every_steps: int = 500,
        checkpoint_dir: str | Path | None = None,
        checkpoint_every_steps: int = 50_000,
    ) -> bool:
        """Train until every member is done (or ``max_steps`` more steps); True when done.

        ``progress(trainer, seed_steps_per_s)`` is called every ``progress_every_steps``;
        with ``checkpoint_dir`` a checkpoint is written every ``checkpoint_every_steps``
        steps and when it returns (as :meth:`DQNTrainer.run`).
        """
        start_step = self.global_step
        last_t, last_seed_steps = time.perf_counter(), self.counts.seed_steps
        while not self.finished and (
            max_steps is None or self.global_step - start_step < max_steps
        ):
            self.step()
            if checkpoint_dir is not None and self.global_step % checkpoint_every_steps == 0:
                self.save_checkpoint(checkpoint_dir)
            if progress is not None and self.global_step % progress_every_steps == 0:
                now = time.perf_counter()
                rate = (self.counts.seed_steps - last_seed_steps) / max(now - last_t, 1e-9)
                progress(self, rate)
                last_t, last_seed_steps = now, self.counts.seed_steps
        if checkpoint_dir is not None:
            self.save_checkpoint(checkpoint_dir)
        return self.finished

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint holds (``agents.population_checkpoint``)."""
        return population_checkpoint.state_dict(self)

    def save_checkpoint(self, directory: str | Path) -> Path:
        """Write ``directory/checkpoint.pt`` safely; the one before becomes the previous."""
        return population_checkpoint.save(self, directory)

    @classmethod
    def load_checkpoint(
        cls,
        directory: str | Path,
        demos: Demonstrations | None = None,
        device: str = "cpu",
        report: Callable[[str], None] | None = None,
    ) -> PopulationTrainer:
        """Rebuild a trainer from ``directory/checkpoint.pt`` (on ``device``); it
        continues bit for bit. Falls back to the previous checkpoint as DQNTrainer does."""
        return population_checkpoint.load(cls, directory, demos, device, report)

    # --------------------------------------------------------------- results

    def results(self) -> list[TrainResult]:
        """One :class:`~agents.dqn.TrainResult` per member, in order, shaped exactly as
        :meth:`DQNTrainer.result` makes it (same episode columns; params batched over the
        member's seeds, unpadded to its own layer sizes)."""
        where = {s.index: (p, j) for p in self.programs for j, s in enumerate(p.slots)}
        out = []
        for m, member in enumerate(self.members):
            mine = [s for s in self.slots if s.member == m]
            weights = [where[s.index][0].weights_of(where[s.index][1]) for s in mine]
            out.append(
                TrainResult(
                    episodes=curve_frame(self.rows[m]),
                    params=[torch.cat(layer) for layer in zip(*weights, strict=True)],
                    seeds=[s.seed for s in mine],
                    config=member.config,
                    env_config=self.env_config,
                    diverged={
                        s.seed: self.diverged[s.index] for s in mine if s.index in self.diverged
                    },
                )
            )
        return out

    def waste(self) -> Waste:
        """The run's seed-steps and how many were waiting (see :class:`Waste`)."""
        c = self.counts
        return Waste(c.seed_steps, c.after_member_finished, c.after_seed_finished, c.computed)

    @property
    def member_steps_wasted(self) -> int:
        """Seed-steps after their member had finished (:attr:`Waste.after_member_finished`)."""
        return self.counts.after_member_finished

    @property
    def member_steps(self) -> list[int]:
        """Environment steps each member trained for (until all its seeds finished)."""
        return list(self.counts.per_member)


__all__ = ["LAYOUTS", "Layout", "Member", "PopulationBounds", "PopulationTrainer", "Waste"]
