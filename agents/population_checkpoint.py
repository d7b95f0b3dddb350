"""Checkpoints of a population: what one holds, declared once, and its safe writing.

A checkpoint is the trainer's constructor arguments (it is rebuilt from them) and then
its state: the loop's counters and curves, every slot's random streams, the vector
environment, and each program's networks, optimiser state and replay rings. Loading it
continues bit for bit; tensors are stored on the CPU and loaded onto any device.
"""

from __future__ import annotations

import os
import sys
import tempfile
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from agents.config import DQNConfig
from agents.dqn import CheckpointError
from agents.population_program import Program
from agents.population_types import Member, PopulationBounds
from lander.config import stored_env
from lander.demo_file import Demonstrations
from lander.vocabulary import CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE

if TYPE_CHECKING:
    from agents.population import PopulationTrainer

FORMAT = 1
KIND = "dqn-population"

#: The trainer's state besides its constructor arguments, as plain attributes.
TRAINER_FIELDS = ("global_step", "episode_count", "active", "loss_sum", "updates", "rows")
#: A program's tensors (lists of them, batched over its live slots) and replay rings.
PROGRAM_TENSORS = ("params", "target", "square_avg")
PROGRAM_MEMORY = ("obs", "action", "reward", "next_obs", "done")


def state_dict(trainer: PopulationTrainer) -> dict[str, Any]:
    """Everything :func:`load` needs: tensors (on the CPU) and plain values."""
    state: dict[str, Any] = {
        "format": FORMAT,
        "kind": KIND,
        "members": [
            {"config": m.config.to_dict(), "seeds": list(m.seeds)} for m in trainer.members
        ],
        "env_config": trainer.env_config.to_dict(),
        "n_episodes": trainer.n_episodes,
        "bounds": asdict(trainer.bounds),
        "layout": trainer.layout,
        "fixed_shapes": trainer.fixed_shapes,
        "diverged": [[i, e] for i, e in trainer.diverged.items()],
        "counts": asdict(trainer.counts),
        "obs": torch.from_numpy(trainer.obs.copy()),
        "env": {
            k: v if k == "rng_states" else torch.from_numpy(np.ascontiguousarray(v))
            for k, v in trainer.env.get_state().items()
        },
        "explore": [s.streams.explore.bit_generator.state for s in trainer.slots],
        "sample": [s.streams.sample.bit_generator.state for s in trainer.slots],
        "programs": [_program_state(p) for p in trainer.programs],
    }
    state.update({key: getattr(trainer, key) for key in TRAINER_FIELDS})
    return state


def _program_state(program: Program) -> dict[str, Any]:
    state: dict[str, Any] = {"live": list(program.live)}
    for key in PROGRAM_TENSORS:
        state[key] = [t.detach().cpu().clone() for t in getattr(program, key)]
    state["final"] = [[j, [t.cpu() for t in ts]] for j, ts in program.final.items()]
    state.update({key: getattr(program, key).cpu() for key in PROGRAM_MEMORY})
    return state


def _load_program(program: Program, state: dict[str, Any]) -> None:
    dev = program.device
    program.live = [int(j) for j in state["live"]]
    program.params = [t.to(dev).requires_grad_() for t in state["params"]]
    program.target = [t.to(dev) for t in state["target"]]
    program.square_avg = [t.to(dev) for t in state["square_avg"]]
    program.final = {int(j): [t.to(dev) for t in ts] for j, ts in state["final"]}
    for key in PROGRAM_MEMORY:
        getattr(program, key).copy_(state[key])
    program.relayout()


def from_state(
    cls: type[PopulationTrainer],
    state: dict[str, Any],
    demos: Demonstrations | None,
    device: str,
) -> PopulationTrainer:
    """A trainer rebuilt from its constructor arguments, then given the saved state."""

    bounds = state["bounds"]
    trainer = cls(
        [Member(DQNConfig.from_dict(m["config"]), tuple(m["seeds"])) for m in state["members"]],
        stored_env(state["env_config"]),
        state["n_episodes"],
        demos,
        bounds=PopulationBounds(**{**bounds, "hidden": tuple(bounds["hidden"])}),
        layout=state["layout"],
        device=device,
        fixed_shapes=state["fixed_shapes"],
    )
    for key in TRAINER_FIELDS:
        value = state[key]
        setattr(trainer, key, list(value) if isinstance(value, list) else value)
    trainer.diverged = {int(i): int(e) for i, e in state["diverged"]}
    for key, value in state["counts"].items():
        setattr(trainer.counts, key, list(value) if isinstance(value, list) else value)
    trainer.obs = state["obs"].numpy().copy()
    trainer.env.set_state(
        {k: v if k == "rng_states" else v.numpy() for k, v in state["env"].items()}
    )
    for slot, explore, sample in zip(trainer.slots, state["explore"], state["sample"], strict=True):
        slot.streams.explore.bit_generator.state = explore
        slot.streams.sample.bit_generator.state = sample
    for program, saved in zip(trainer.programs, state["programs"], strict=True):
        _load_program(program, saved)
    return trainer


def save(trainer: PopulationTrainer, directory: str | Path) -> Path:
    """Write ``directory/checkpoint.pt`` safely (as :meth:`DQNTrainer.save_checkpoint`:
    a fresh file, flushed and renamed over it; the one before becomes the previous)."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / CHECKPOINT_FILE
    fd, tmp_name = tempfile.mkstemp(prefix=".checkpoint.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as f:
            torch.save(state_dict(trainer), f)
            f.flush()
            os.fsync(f.fileno())
        if path.is_file():
            os.replace(path, directory / PREVIOUS_CHECKPOINT_FILE)
        os.replace(tmp_name, path)
    except BaseException:
        Path(tmp_name).unlink(missing_ok=True)
        raise
    return path


def load(
    cls: type[PopulationTrainer],
    directory: str | Path,
    demos: Demonstrations | None,
    device: str,
    report: Callable[[str], None] | None,
) -> PopulationTrainer:
    """The trainer of ``directory/checkpoint.pt``, else of the previous checkpoint (said
    through ``report``); :class:`CheckpointError` naming the files when neither reads."""
    directory = Path(directory)
    latest, previous = directory / CHECKPOINT_FILE, directory / PREVIOUS_CHECKPOINT_FILE
    if not latest.is_file() and not previous.is_file():
        raise FileNotFoundError(f"no checkpoint at {latest}")
    problems = []
    for path in (latest, previous):
        if not path.is_file():
            problems.append(f"{path.name} is missing")
            continue
        try:
            state = _read(path)
        except CheckpointError as exc:
            problems.append(str(exc))
            continue
        if path == previous:
            say = report or (lambda text: print(text, file=sys.stderr))
            say(f"{problems[0]}; resuming from the previous checkpoint {path}")
        return from_state(cls, state, demos, device)
    raise CheckpointError(f"no readable checkpoint in {directory}: " + "; ".join(problems))


def _read(path: Path) -> dict[str, Any]:
    try:
        state = torch.load(path, weights_only=True)
    except Exception as exc:  # a damaged file fails in zip, pickle or tensor reading
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path} is damaged ({first})") from None
    if not isinstance(state, dict) or state.get("kind") != KIND:
        found = state.get("kind") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path}: not a population checkpoint (kind {found!r})")
    if state.get("format") != FORMAT:
        raise CheckpointError(f"{path}: unsupported checkpoint format {state.get('format')!r}")
    return state


__all__ = ["FORMAT", "KIND", "load", "save", "state_dict"]
