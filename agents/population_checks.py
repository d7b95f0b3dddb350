"""The population trainer's checks of its input: one line naming the field (issue 17)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

from agents.config import AgentConfigError
from lander.demo_file import Demonstrations

if TYPE_CHECKING:
    import torch

    from agents.population_types import Member, PopulationBounds
    from agents.replay import DemoMemory

DEVICES = ("cpu", "cuda", "mps")


def check_members(members: Sequence[Member]) -> None:
    if not members:
        raise AgentConfigError("members = []; allowed: at least one Member")
    for m, member in enumerate(members):
        seeds = list(member.seeds)
        if not seeds or len(set(seeds)) != len(seeds):
            raise AgentConfigError(
                f"members[{m}].seeds = {seeds!r}; allowed: distinct integers, at least one"
            )


def check_depths(members: Sequence[Member]) -> None:
    depth = len(members[0].config.hidden)
    for m, member in enumerate(members):
        if len(member.config.hidden) != depth:
            raise AgentConfigError(
                f"members[{m}].config.hidden = {member.config.hidden!r} has "
                f"{len(member.config.hidden)} layers; allowed in layout 'padded': {depth} "
                "layers, as members[0] (zero padding cannot add layers; use layout 'grouped')"
            )


def check_within(members: Sequence[Member], bounds: PopulationBounds, layout: str) -> None:
    for m, member in enumerate(members):
        c = member.config
        if layout == "padded":
            if len(c.hidden) != len(bounds.hidden):
                raise AgentConfigError(
                    f"members[{m}].config.hidden = {c.hidden!r}; allowed in layout 'padded': "
                    f"{len(bounds.hidden)} layers, as bounds.hidden = {bounds.hidden!r}"
                )
            if any(w > b for w, b in zip(c.hidden, bounds.hidden, strict=True)):
                raise AgentConfigError(
                    f"members[{m}].config.hidden = {c.hidden!r} is above the bounds; "
                    f"allowed: each layer <= bounds.hidden = {bounds.hidden!r}"
                )
        for key in ("batch_size", "k_demo", "replay_capacity"):
            if getattr(c, key) > getattr(bounds, key):
                raise AgentConfigError(
                    f"members[{m}].config.{key} = {getattr(c, key)!r} is above the bounds; "
                    f"allowed: <= bounds.{key} = {getattr(bounds, key)!r}"
                )


def resolve_device(name: str) -> torch.device:
    """``name`` as a torch device, or one line saying which devices this machine has."""
    import torch

    available = ["cpu"]
    if torch.cuda.is_available():
        available.append("cuda")
    if torch.backends.mps.is_available():
        available.append("mps")
    kind = str(name).split(":", 1)[0]
    if kind not in DEVICES:
        raise AgentConfigError(f"device = {name!r}; allowed: {', '.join(DEVICES)}")
    if kind not in available:
        raise AgentConfigError(
            f"device = {name!r}: not available on this machine; allowed: {', '.join(available)}"
        )
    return torch.device(name)


def demo_memory(demos: Demonstrations, device: torch.device) -> DemoMemory:
    from agents.replay import DemoMemory

    memory = DemoMemory(demos.obs, demos.action, demos.reward, demos.next_obs, demos.terminated)
    for name in ("obs", "action", "reward", "next_obs", "done"):
        setattr(memory, name, getattr(memory, name).to(device))
    return memory


__all__ = [
    "DEVICES",
    "check_depths",
    "check_members",
    "check_within",
    "demo_memory",
    "resolve_device",
]
