"""The arithmetic of the tanh networks, at the speed of the CPU: matrix products and tanh.

Two kernels replace torch's on CPU tensors, where they were the step's cost (torch's
profiler over the K = 8 DQN step: ``baddbmm`` + ``bmm`` 53 % of its CPU time, ``tanh`` 32 %):

- :func:`matmul`: numpy's ``matmul`` on the tensors' own memory, that is OpenBLAS's sgemm
  (held at its Haswell kernels by the portable arithmetic level, :mod:`lander.numerics`),
  one call per batch slice. At the layer sizes of the thesis it is 1.2-3x torch's ``bmm``
  (MKL, held at AVX2 by the same level); ``BENCHMARKS.md`` has the figures. Each slice is
  its own product, so a seed's numbers still do not depend on the other seeds of its batch.
- :func:`tanh_`: numpy's float32 ``tanh`` (its X86_V3 kernel at the portable level) on the
  tensor's memory, 2-2.5x torch's ``tanh``. Measured against float64's tanh over 116 M
  float32 values (every 37th positive finite one, and their negatives): within 1.1e-7
  relative, 6.0e-8 absolute, that is within one unit in the last place
  (``tests/agents/test_kernels.py`` holds it to two). ``2 sigmoid(2z) - 1`` with torch's
  sigmoid was a third faster again, but torch computes the last elements of a tensor
  (those past its last full vector) with another formula than the rest, so an element's
  bits would depend on the tensor's size: on which seeds share the batch. numpy's kernels
  compute every element alike.

Everything else, and every tensor on another device or one that records gradients, takes
torch's own operations (``torch.tanh``, ``torch.bmm``), so the GPU path and autograd are as
before, except that a CPU layer whose weights record gradients (the population program's
autograd step) takes the same kernels through :class:`torch.autograd.Function`s with the
same backward formulas as :func:`agents.qnet.backward`, so both give the same bits.
numpy's BLAS computes in one thread at the portable level (``OPENBLAS_NUM_THREADS=1``,
:mod:`lander.numerics`): OpenBLAS's split of a product among threads changes its rounding.
"""

from __future__ import annotations

import numpy as np
import torch


def _on_cpu(*tensors: torch.Tensor) -> bool:
    """True when numpy may compute on these tensors' memory: on the CPU, float32 or
    float64, and no gradient to record."""
    return all(
        t.device.type == "cpu" and not t.requires_grad and t.dtype in _NUMPY_DTYPES for t in tensors
    )


def _cpu_autograd(*tensors: torch.Tensor) -> bool:
    """True for CPU tensors numpy can read of which one records a gradient."""
    return (
        torch.is_grad_enabled()
        and any(t.requires_grad for t in tensors)
        and all(t.device.type == "cpu" and t.dtype in _NUMPY_DTYPES for t in tensors)
    )


_NUMPY_DTYPES = (torch.float32, torch.float64)


def _blas_view(t: torch.Tensor) -> np.ndarray:
    """``t`` as a numpy array BLAS can read in place (one unit stride in the last two
    dimensions); a copy only when it has none."""
    a = t.numpy()
    if a.strides[-1] != a.itemsize and a.strides[-2] != a.itemsize:
        a = np.ascontiguousarray(a)
    return a


def matmul(a: torch.Tensor, b: torch.Tensor, out: torch.Tensor | None = None) -> torch.Tensor:
    """``a @ b`` over a batch, (K, n, m) @ (K, m, p) -> (K, n, p), into ``out`` if given
    (a contiguous tensor of that shape, not overlapping ``a`` or ``b``)."""
    if not _on_cpu(a, b):
        return torch.bmm(a, b) if out is None else torch.bmm(a, b, out=out)
    if out is None:
        out = torch.empty((a.shape[0], a.shape[1], b.shape[2]), dtype=a.dtype)
    np.matmul(_blas_view(a), _blas_view(b), out=out.numpy())
    return out


def tanh_(z: torch.Tensor) -> torch.Tensor:
    """tanh of ``z`` in place (numpy's kernel on the CPU, torch's elsewhere); returns ``z``."""
    if not _on_cpu(z):
        return z.tanh_()
    a = z.numpy()
    np.tanh(a, out=a)
    return z


def linear_tanh(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``tanh(h @ weight + bias)`` for a batch of layers (bias (K, 1, p)), a new tensor."""
    if _cpu_autograd(h, weight, bias):
        y: torch.Tensor = _LinearTanh.apply(h, weight, bias)
        return y
    if not _on_cpu(h, weight, bias):
        return torch.tanh(torch.baddbmm(bias, h, weight))
    return tanh_(matmul(h, weight).add_(bias))


def linear(h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor) -> torch.Tensor:
    """``h @ weight + bias`` for a batch of layers (bias (K, 1, p)), a new tensor."""
    if _cpu_autograd(h, weight, bias):
        q: torch.Tensor = _Linear.apply(h, weight, bias)
        return q
    if not _on_cpu(h, weight, bias):
        return torch.baddbmm(bias, h, weight)
    return matmul(h, weight).add_(bias)


Ctx = torch.autograd.function.FunctionCtx
Grads = tuple[torch.Tensor | None, torch.Tensor | None, torch.Tensor | None]


def _layer_grads(ctx: Ctx, g: torch.Tensor, h: torch.Tensor, weight: torch.Tensor) -> Grads:
    """d/d(h, weight, bias) of ``h @ weight + bias`` given ``g``: :func:`agents.qnet.backward`'s
    formulas and kernels."""
    needs = ctx.needs_input_grad  # type: ignore[attr-defined]
    g_h = matmul(g, weight.transpose(1, 2)) if needs[0] else None
    g_w = matmul(h.transpose(1, 2), g) if needs[1] else None
    g_b = torch.sum(g, dim=[1], keepdim=True) if needs[2] else None
    return g_h, g_w, g_b


class _Linear(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Ctx, h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor
    ) -> torch.Tensor:
        h, weight = h.detach(), weight.detach()
        ctx.save_for_backward(h, weight)
        return linear(h, weight, bias.detach())

    @staticmethod
    def backward(ctx: Ctx, g: torch.Tensor) -> Grads:
        h, weight = ctx.saved_tensors  # type: ignore[attr-defined]
        return _layer_grads(ctx, g.contiguous(), h, weight)


class _LinearTanh(torch.autograd.Function):
    @staticmethod
    def forward(
        ctx: Ctx, h: torch.Tensor, weight: torch.Tensor, bias: torch.Tensor
    ) -> torch.Tensor:
        h, weight = h.detach(), weight.detach()
        y = linear_tanh(h, weight, bias.detach())
        ctx.save_for_backward(h, weight, y)
        return y

    @staticmethod
    def backward(ctx: Ctx, g: torch.Tensor) -> Grads:
        h, weight, y = ctx.saved_tensors  # type: ignore[attr-defined]
        return _layer_grads(ctx, torch.ops.aten.tanh_backward(g, y), h, weight)


class _Tanh(torch.autograd.Function):
    """The CPU tanh kernel with autograd's tanh derivative, ``(1 - y^2) g``."""

    @staticmethod
    def forward(ctx: torch.autograd.function.FunctionCtx, z: torch.Tensor) -> torch.Tensor:
        y = tanh_(z.detach().clone())
        ctx.save_for_backward(y)
        return y

    @staticmethod
    def backward(ctx: torch.autograd.function.FunctionCtx, g: torch.Tensor) -> torch.Tensor:
        (y,) = ctx.saved_tensors  # type: ignore[attr-defined]
        return torch.ops.aten.tanh_backward(g, y)


class Tanh(torch.nn.Module):
    """``torch.nn.Tanh`` with the CPU kernel (and torch's own elsewhere), for networks that
    train through autograd (SB3's policies)."""

    def forward(self, z: torch.Tensor) -> torch.Tensor:
        if z.device.type != "cpu" or z.dtype not in _NUMPY_DTYPES:
            return torch.tanh(z)
        if not torch.is_grad_enabled() or not z.requires_grad:
            return tanh_(z.clone())
        out: torch.Tensor = _Tanh.apply(z)
        return out


__all__ = ["Tanh", "linear", "linear_tanh", "matmul", "tanh_"]
