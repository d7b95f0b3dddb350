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

    def __init__(self, n_seeds: int, capacity: int, obs_dim: int) -> None:
        self.capacity = capacity
        self.obs = torch.zeros((n_seeds, capacity, obs_dim))
        self.action = torch.zeros((n_seeds, capacity), dtype=torch.long)
        self.reward = torch.zeros((n_seeds, capacity))
        self.next_obs = torch.zeros((n_seeds, capacity, obs_dim))
        self.done = torch.zeros((n_seeds, capacity))
        self.position = 0  # next slot to write
        self.size = 0
        self._rows = torch.arange(n_seeds)[:, None]

    def add(
        self,
        obs: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_obs: np.ndarray,
        done: np.ndarray,
    ) -> None:
        """Store one transition per seed, overwriting the oldest when full."""
        p = self.position
        self.obs[:, p] = torch.from_numpy(obs)
        self.action[:, p] = torch.from_numpy(action)
        self.reward[:, p] = torch.from_numpy(reward.astype(np.float32))
        self.next_obs[:, p] = torch.from_numpy(next_obs)
        self.done[:, p] = torch.from_numpy(done.astype(np.float32))
        self.position = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def gather(self, index: torch.Tensor) -> Batch:
        """Transitions at ``index`` (K, n): row k's indices into seed k's memory."""
        r = self._rows
        return Batch(
            self.obs[r, index],
            self.action[r, index],
            self.reward[r, index],
            self.next_obs[r, index],
            self.done[r, index],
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
    ) -> None:
        self.obs = torch.as_tensor(np.asarray(obs, dtype=np.float32))
        self.action = torch.as_tensor(np.asarray(action, dtype=np.int64))
        self.reward = torch.as_tensor(np.asarray(reward, dtype=np.float32))
        self.next_obs = torch.as_tensor(np.asarray(next_obs, dtype=np.float32))
        self.done = torch.as_tensor(np.asarray(terminated, dtype=np.float32))
        self.size = int(self.obs.shape[0])

    def gather(self, index: torch.Tensor) -> Batch:
        return Batch(
            self.obs[index],
            self.action[index],
            self.reward[index],
            self.next_obs[index],
            self.done[index],
        )


__all__ = ["Batch", "DemoMemory", "ReplayMemory"]
