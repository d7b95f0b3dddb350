"""K Q-networks as one set of batched weights (one slice of every tensor per seed).

A network is a list of (weight, bias) pairs with weight (K, n_in, n_out) and bias
(K, 1, n_out); the forward pass is ``baddbmm`` per layer, so seed k's numbers depend only
on seed k's slice (on CPU ``bmm`` gives bitwise-identical rows for K = 1 and K = 8).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
import torch

Params = list[torch.Tensor]  # [W1, b1, W2, b2, ...]


def init_params(layer_sizes: Sequence[int], rngs: Sequence[np.random.Generator]) -> Params:
    """Glorot-uniform weights and zero biases (the Keras defaults), one seed per generator.

    Args:
        layer_sizes: [n_obs, N1, ..., n_actions].
        rngs: one generator per seed; seed k's weights are drawn from ``rngs[k]`` only.
    """
    params: Params = []
    for n_in, n_out in itertools.pairwise(layer_sizes):
        limit = np.sqrt(6.0 / (n_in + n_out))
        w = np.stack([rng.uniform(-limit, limit, size=(n_in, n_out)) for rng in rngs])
        params.append(torch.tensor(w, dtype=torch.float32))
        params.append(torch.zeros((len(rngs), 1, n_out), dtype=torch.float32))
    return params


def forward(params: Params, x: torch.Tensor) -> torch.Tensor:
    """Q-values (K, n, n_actions) for observations x (K, n, n_obs); tanh hidden layers."""
    h = x
    last = len(params) // 2 - 1
    for layer in range(last + 1):
        h = torch.baddbmm(params[2 * layer + 1], h, params[2 * layer])
        if layer < last:
            h = torch.tanh(h)
    return h


def select(params: Params, seeds: Sequence[int]) -> Params:
    """The networks of some seeds, as a smaller batch (copies)."""
    index = torch.as_tensor(list(seeds), dtype=torch.long)
    return [p.detach()[index].clone() for p in params]


__all__ = ["Params", "forward", "init_params", "select"]
