"""K Q-networks as one set of batched weights (one slice of every tensor per seed).

A network is a list of (weight, bias) pairs with weight (K, n_in, n_out) and bias
(K, 1, n_out); each layer is one batched product (:mod:`agents.kernels`), one product per
slice, so seed k's numbers depend only on seed k's slice (the same bits for K = 1 and 8).
"""

from __future__ import annotations

import inspect
import itertools
from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from agents.kernels import linear, linear_tanh, matmul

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
    """Q-values (K, n, n_actions) for observations x (K, n, n_obs); tanh hidden layers
    (:mod:`agents.kernels`' products and tanh)."""
    h = x
    last = len(params) // 2 - 1
    for layer in range(last):
        h = linear_tanh(h, params[2 * layer], params[2 * layer + 1])
    return linear(h, params[2 * last], params[2 * last + 1])


def forward_train(params: Params, x: torch.Tensor) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """:func:`forward`'s Q-values, and every layer's input ``[x, h1, ...]`` for :func:`backward`
    (the same operations, so the Q-values are bit for bit those of :func:`forward`)."""
    inputs = [x]
    h = x
    last = len(params) // 2 - 1
    for layer in range(last):
        h = linear_tanh(h, params[2 * layer], params[2 * layer + 1])
        inputs.append(h)
    return linear(h, params[2 * last], params[2 * last + 1]), inputs


def backward(
    params: Params, inputs: Sequence[torch.Tensor], grad_q: torch.Tensor, grads: Params
) -> None:
    """Write d loss / d params into ``grads`` (tensors shaped like ``params``), given
    d loss / d Q-values ``grad_q`` and :func:`forward_train`'s ``inputs``.

    Autograd's formulas for a layer ``h W + b`` and tanh (torch's derivatives.yaml: the
    bias gradient summed over the rows, the weight gradient ``h^T g``, the input gradient
    ``g W^T``, then ``tanh_backward``, (1 - y^2) g), without building a graph; the products
    are :func:`agents.kernels.matmul`'s. ``tests/agents/test_kernels.py`` checks the step
    against a float64 autograd reference.
    """
    g = grad_q
    for layer in range(len(params) // 2 - 1, -1, -1):
        torch.sum(g, dim=[1], keepdim=True, out=grads[2 * layer + 1])
        matmul(inputs[layer].transpose(1, 2), g, out=grads[2 * layer])
        if layer > 0:
            g_h = matmul(g, params[2 * layer].transpose(1, 2))
            g = torch.ops.aten.tanh_backward(g_h, inputs[layer])


def flatten(params: Params) -> tuple[torch.Tensor, Params]:
    """One buffer holding ``params`` back to back, and views of it shaped like them.

    An element-wise update of the buffer (RMSprop) is one call instead of one per tensor,
    and computes each element exactly as the per-tensor calls would.
    """
    flat = torch.cat([p.detach().reshape(-1) for p in params])
    views, offset = [], 0
    for p in params:
        views.append(flat[offset : offset + p.numel()].view(p.shape))
        offset += p.numel()
    return flat, views


class FlatRMSprop:
    """torch's RMSprop (no momentum, not centred, no weight decay) on weights held in one
    flat buffer: each operation of its step is one call on every weight at once.

    :attr:`optimizer` is a real ``torch.optim.RMSprop`` over :attr:`params` (views of the
    buffer): its ``param_groups`` give the step its hyperparameters (so they can change
    in flight). :meth:`state_dict` is torch's, so checkpoints keep their layout. torch's
    optimiser is made on first use (a hyperparameter change, a load), not before: the
    first one a process makes imports ``torch._dynamo``, about 1.5 s of a fresh Ray
    worker, which a run that only checkpoints need not pay. Until then the step uses the
    hyperparameters given here and :meth:`state_dict` writes torch's layout itself.

    The state (steps, square averages) is held in flat buffers from the first step on; a
    loaded state is adopted at the next step. The step is ``_single_tensor_rmsprop``'s:
    ``square_avg.mul_(alpha).addcmul_(g, g, value=1 - alpha)``,
    ``avg = square_avg.sqrt().add_(eps)``, ``param.addcdiv_(g, avg, value=-lr)``, the
    same operations on the same elements, so the same numbers.
    """

    def __init__(self, params: Params, lr: float, alpha: float, eps: float) -> None:
        self.flat, self.params = flatten(params)
        # The caller writes the gradients into these before each step.
        self.flat_grads, self.grads = flatten([torch.zeros_like(p) for p in params])
        self._group = {**_rmsprop_defaults(), "lr": lr, "alpha": alpha, "eps": eps}
        """The one param group's hyperparameters, until torch's optimiser is made."""
        self._optimizer: torch.optim.RMSprop | None = None
        self._square_avg: torch.Tensor | None = None  # flat; None until the first step
        self._square_views: Params = []  # one view of it per weight
        self._steps: torch.Tensor | None = None

    @property
    def optimizer(self) -> torch.optim.RMSprop:
        """torch's optimiser over :attr:`params`, holding (views of) the state so far."""
        if self._optimizer is None:
            self._optimizer = torch.optim.RMSprop(self.params, **self._group)
            self._optimizer.register_load_state_dict_post_hook(self._forget)
            if self._steps is not None:
                self._expose_state(self._steps, self._square_views)
        return self._optimizer

    def _hyperparameters(self) -> dict[str, Any]:
        """The param group the next step uses: torch's once its optimiser is made."""
        return self._group if self._optimizer is None else self._optimizer.param_groups[0]

    def state_dict(self) -> dict[str, Any]:
        """torch's ``RMSprop.state_dict()`` of this optimiser, without making torch's
        optimiser if it was not made yet."""
        if self._optimizer is not None:
            return self._optimizer.state_dict()
        state: dict[int, dict[str, torch.Tensor]] = {}
        if self._steps is not None:
            state = {
                i: {"step": self._steps[i], "square_avg": self._square_views[i]}
                for i in range(len(self.params))
            }
        group = {**self._group, "params": list(range(len(self.params)))}
        return {"state": state, "param_groups": [group]}

    def load_state_dict(self, saved: dict[str, Any]) -> None:
        """Load a ``state_dict`` (through torch's optimiser, which checks it)."""
        self.optimizer.load_state_dict(saved)

    def step(self) -> None:
        group = self._hyperparameters()
        lr, alpha, eps = group["lr"], group["alpha"], group["eps"]
        if self._square_avg is None or self._steps is None:
            self._square_avg, self._steps = self._adopt_state()
        g = self.flat_grads
        self._steps += 1
        self._square_avg.mul_(alpha).addcmul_(g, g, value=1 - alpha)
        avg = self._square_avg.sqrt().add_(eps)
        self.flat.addcdiv_(g, avg, value=-lr)

    def _adopt_state(self) -> tuple[torch.Tensor, torch.Tensor]:
        """The state in flat buffers: a copy of what torch's optimiser holds (after a
        load), or zeros, as torch's first step creates them; the optimiser, once made,
        then holds views of them."""
        group = self._hyperparameters()
        if any(group[k] for k in ("momentum", "centered", "weight_decay", "maximize")):
            raise ValueError("FlatRMSprop has no momentum, centring or weight decay")
        steps = torch.zeros(len(self.params))  # on the host, as torch keeps them
        squares = [torch.zeros_like(p) for p in self.params]
        if self._optimizer is not None:
            for i, p in enumerate(self.params):
                state = self._optimizer.state[p]
                if state:
                    steps[i] = state["step"]
                    squares[i].copy_(state["square_avg"])
        square_avg, self._square_views = flatten(squares)
        if self._optimizer is not None:
            self._expose_state(steps, self._square_views)
        return square_avg, steps

    def _expose_state(self, steps: torch.Tensor, squares: Params) -> None:
        assert self._optimizer is not None
        for i, p in enumerate(self.params):
            self._optimizer.state[p] = {"step": steps[i], "square_avg": squares[i]}

    def _forget(self, optimizer: torch.optim.Optimizer) -> None:
        # A loaded state replaced the optimiser's tensors: adopt them at the next step.
        self._square_avg = self._steps = None


def _rmsprop_defaults() -> dict[str, Any]:
    """torch's RMSprop hyperparameters and their defaults, as its param group holds them."""
    signature = inspect.signature(torch.optim.RMSprop.__init__)
    return {
        name: p.default
        for name, p in signature.parameters.items()
        if p.default is not inspect.Parameter.empty
    }


def select(params: Params, seeds: Sequence[int]) -> Params:
    """The networks of some seeds, as a smaller batch (copies)."""
    index = torch.as_tensor(list(seeds), dtype=torch.long)
    return [p.detach()[index].clone() for p in params]


__all__ = [
    "FlatRMSprop",
    "Params",
    "backward",
    "flatten",
    "forward",
    "forward_train",
    "init_params",
    "select",
]
