"""Replay memories for K seeds as preallocated tensors.

All seeds step their environments in lockstep, so every seed adds exactly one transition
per step and the FIFO write position is shared; what differs per seed is the data and the
indices each seed's own generator draws.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
import torch


@dataclass
class Batch:
    obs: torch.Tensor  # (K, n, obs_dim)
    action: torch.Tensor  # (K, n) int64
    reward: torch.Tensor  # (K, n)
    next_obs: torch.Tensor  # (K, n, obs_dim)
    done: torch.Tensor  # (K, n) 1.0 where the next state's value is 0

    @staticmethod
    def cat(a: Batch, b: Batch) -> Batch:
        return Batch(
            *(torch.cat([x, y], dim=1) for x, y in zip(a.astuple(), b.astuple(), strict=True))
        )

    def astuple(self) -> tuple[torch.Tensor, ...]:
        return (self.obs, self.action, self.reward, self.next_obs, self.done)


class ReplayMemory:
    """K FIFO memories of ``capacity`` transitions each, in one tensor per field."""

    def __init__(
        self, n_seeds: int, capacity: int, obs_dim: int, device: torch.device | str = "cpu"
    ) -> None:
        self.capacity = capacity
        self.device = torch.device(device)
        self.obs = torch.zeros((n_seeds, capacity, obs_dim), device=device)
        self.action = torch.zeros((n_seeds, capacity), dtype=torch.long, device=device)
        self.reward = torch.zeros((n_seeds, capacity), device=device)
        self.next_obs = torch.zeros((n_seeds, capacity, obs_dim), device=device)
        self.done = torch.zeros((n_seeds, capacity), device=device)
        self.position = 0  # next slot to write
        self.size = 0
        # Row k's slot j is element k * capacity + j of a field seen as one long row.
        self._row_start = (torch.arange(n_seeds) * capacity)[:, None].to(device)

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        done: np.ndarray,
    ) -> None:
        """Store one transition per seed, overwriting the oldest when full."""
        p, device = self.position, self.device
        self.obs[:, p] = torch.from_numpy(obs).to(device)
        self.action[:, p] = torch.from_numpy(action).to(device)
        self.reward[:, p] = torch.from_numpy(reward.astype(np.float32)).to(device)
        self.next_obs[:, p] = torch.from_numpy(next_obs).to(device)
        self.done[:, p] = torch.from_numpy(done.astype(np.float32)).to(device)
        self.position = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def gather(self, index: torch.Tensor) -> Batch:
        """Transitions at ``index`` (K, n): row k's indices into seed k's memory.

        One ``index_select`` per field on the memory seen as one long row (a copy, so the
        same values as ``field[rows, index]``, in less time).
        """
        k, n = index.shape
        flat = (index.to(self.device) + self._row_start).view(-1)
        obs_dim = self.obs.shape[2]

        def take(field: torch.Tensor) -> torch.Tensor:
            rows = field.view(k * self.capacity, -1).index_select(0, flat)
            return rows.view(k, n, obs_dim) if field.dim() == 3 else rows.view(k, n)

        return Batch(
            take(self.obs),
            take(self.action),
            take(self.reward),
            take(self.next_obs),
            take(self.done),
        )

    def state_dict(self) -> dict[str, Any]:
        return {
            "obs": self.obs,
            "action": self.action,
            "reward": self.reward,
            "next_obs": self.next_obs,
            "done": self.done,
            "position": self.position,
            "size": self.size,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name in ("obs", "action", "reward", "next_obs", "done"):
            getattr(self, name).copy_(state[name])
        self.position = int(state["position"])
        self.size = int(state["size"])


class DemoMemory:
    """A fixed memory of demonstration transitions shared (read-only) by all seeds."""

    def __init__(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        terminated: np.ndarray,
        device: torch.device | str = "cpu",
    ) -> None:
        def put(values: np.ndarray, dtype: Any) -> torch.Tensor:
            return torch.as_tensor(np.asarray(values, dtype=dtype), device=device)

        self.obs = put(obs, np.float32)
        self.action = put(action, np.int64)
        self.reward = put(reward, np.float32)
        self.next_obs = put(next_obs, np.float32)
        self.done = put(terminated, np.float32)
        self.size = int(self.obs.shape[0])

    def gather(self, index: torch.Tensor) -> Batch:
        index = index.to(self.obs.device)
        return Batch(
            self.obs[index],
            self.action[index],
            self.reward[index],
            self.next_obs[index],
            self.done[index],
        )


__all__ = ["Batch", "DemoMemory", "ReplayMemory"]
