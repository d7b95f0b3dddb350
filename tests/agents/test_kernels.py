"""The CPU kernels of agents/kernels.py against independent float64 references.

Tolerances (docs/agents.md, "The arithmetic of the networks"):

- tanh: within 2 units in the last place of float32 of float64's tanh, for every float32
  tried (numpy's kernel is measured within one);
- a product: within ``n u sum_j |a_ij| |b_jk|`` of the float64 product (n the inner size,
  u = 2^-24), the textbook bound for a float32 dot product;
- the DQN step (Q-values and every gradient): within 1e-5 of each tensor's largest
  element (measured: below 6e-7), against autograd in float64 with torch's own tanh and
  products.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from agents.config import PRESET_ENVIRONMENTS, get_preset
from agents.dqn import DQNTrainer
from agents.kernels import Tanh, linear, linear_tanh, matmul, tanh_
from agents.qnet import backward, forward_train
from lander.config import make_config

U32 = 2.0**-24


def _float32s(stride: int) -> np.ndarray:
    """Every ``stride``-th positive finite float32, their negatives, and the edge cases."""
    positive = np.arange(1, 0x7F800000, stride, dtype=np.uint32).view(np.float32)
    edges = np.array([0.0, -0.0, 1e-45, 9.0, 9.02, 44.0, 89.0, 3e38], dtype=np.float32)
    return np.concatenate([positive, -positive, edges, -edges])


def test_tanh_is_within_two_ulp_of_float64s_tanh():
    z = _float32s(stride=997)
    y = tanh_(torch.from_numpy(z.copy())).numpy()
    ref = np.tanh(z.astype(np.float64))
    ulp = np.spacing(np.abs(ref).astype(np.float32)).astype(np.float64)
    assert np.all(np.abs(y - ref) <= 2 * ulp)
    assert tanh_(torch.tensor([np.inf, -np.inf])).tolist() == [1.0, -1.0]


def test_tanh_of_an_element_does_not_depend_on_the_tensor_around_it():
    """torch's vectorised kernels compute a tensor's last partial vector otherwise; a
    seed's numbers would then depend on how many seeds share the batch."""
    x = torch.randn(100_003, generator=torch.Generator().manual_seed(0)) * 3
    whole = tanh_(x.clone())
    for start in (0, 1, 2, 3, 5, 8, 13, 1000):
        for n in (*range(1, 40), 101, 1000):
            assert torch.equal(tanh_(x[start : start + n].clone()), whole[start : start + n])
    rows = x[:100_000].view(1000, 100)  # 100 = 12 full vectors of 8 and 4 left over
    whole = tanh_(rows.clone())
    assert all(torch.equal(tanh_(rows[i].clone()), whole[i]) for i in range(1000))


@pytest.mark.parametrize("transpose", ["none", "a", "b"])
@pytest.mark.parametrize(("n", "m", "p"), [(104, 10, 150), (104, 150, 65), (40, 300, 27)])
def test_a_product_is_within_the_float32_bound_of_float64s(n, m, p, transpose):
    g = torch.Generator().manual_seed(n + m + p)
    a = torch.randn(3, n, m, generator=g) * 4
    b = torch.randn(3, m, p, generator=g)
    if transpose == "a":  # a column-major view, as the weight gradient h^T g reads
        a = a.transpose(1, 2).contiguous().transpose(1, 2)
    if transpose == "b":
        b = b.transpose(1, 2).contiguous().transpose(1, 2)
    got = matmul(a, b).double()
    want = torch.bmm(a.double(), b.double())
    bound = m * U32 * torch.bmm(a.double().abs(), b.double().abs())
    assert torch.all((got - want).abs() <= bound)


def test_each_slice_of_a_batch_is_its_own_product_wherever_it_lies():
    """A seed's layer gives the same bits alone, in a batch, and at an odd address."""
    g = torch.Generator().manual_seed(1)
    h = torch.randn(8, 104, 65, generator=g) * 3
    w = torch.randn(8, 65, 165, generator=g) * 0.2
    bias = torch.randn(8, 1, 165, generator=g)
    batch = linear_tanh(h, w, bias)
    for k in range(8):
        alone = linear_tanh(h[k : k + 1].clone(), w[k : k + 1].clone(), bias[k : k + 1].clone())
        assert torch.equal(alone, batch[k : k + 1])
        shifted = torch.empty(1 + h[k].numel())[1:].view(1, 104, 65)  # 4 bytes off
        shifted.copy_(h[k : k + 1])
        assert torch.equal(linear_tanh(shifted, w[k : k + 1], bias[k : k + 1]), batch[k : k + 1])


@pytest.fixture(scope="module")
def trainer() -> DQNTrainer:
    """A K = 8 reward-optimised trainer past its first updates: real observations, whose
    first layer sees pre-activations of +-1000."""
    scenario, overrides = PRESET_ENVIRONMENTS["reward-optimised"]
    t = DQNTrainer(
        get_preset("reward-optimised"), make_config(scenario, **overrides), list(range(8)), 10
    )
    t.run(max_steps=300)
    return t


def _reference(params64, obs, grad_q):
    """Q-values and gradients by autograd in float64 with torch's own operations."""
    leaves = [p.clone().requires_grad_() for p in params64]
    h = obs
    last = len(leaves) // 2 - 1
    for layer in range(last + 1):
        h = torch.baddbmm(leaves[2 * layer + 1], h, leaves[2 * layer])
        if layer < last:
            h = torch.tanh(h)
    (h * grad_q).sum().backward()
    return h.detach(), [p.grad for p in leaves]


def test_the_step_agrees_with_a_float64_autograd_reference(trainer):
    batch = trainer.sample_batch()
    params = [p.detach().clone() for p in trainer.params]
    grad_q = torch.randn(*batch.obs.shape[:2], trainer.n_actions, dtype=torch.float64)
    q, inputs = forward_train(params, batch.obs)
    grads = [torch.empty_like(p) for p in params]
    backward(params, inputs, grad_q.float(), grads)
    q64, grads64 = _reference([p.double() for p in params], batch.obs.double(), grad_q)
    for mine, theirs in zip([q, *grads], [q64, *grads64], strict=True):
        scale = theirs.abs().max()
        assert (mine.double() - theirs).abs().max() <= 1e-5 * scale


def test_the_autograd_layers_give_the_hand_written_steps_bits(trainer):
    """The population program differentiates the same kernels with autograd."""
    batch = trainer.sample_batch()
    params = [p.detach().clone() for p in trainer.params]
    grad_q = torch.randn(*batch.obs.shape[:2], trainer.n_actions)
    q, inputs = forward_train(params, batch.obs)
    grads = [torch.empty_like(p) for p in params]
    backward(params, inputs, grad_q, grads)
    leaves = [p.clone().requires_grad_() for p in params]
    h = batch.obs
    for layer in range(len(leaves) // 2 - 1):
        h = linear_tanh(h, leaves[2 * layer], leaves[2 * layer + 1])
    out = linear(h, leaves[-2], leaves[-1])
    assert torch.equal(out.detach(), q)
    out.backward(grad_q)
    for mine, leaf in zip(grads, leaves, strict=True):
        assert torch.equal(mine, leaf.grad)


def test_the_tanh_module_differentiates_as_torchs():
    z = (torch.randn(64, 300, generator=torch.Generator().manual_seed(2)) * 2).requires_grad_()
    y = Tanh()(z)
    y.backward(torch.ones_like(y))
    ref = z.detach().double().requires_grad_()
    torch.tanh(ref).backward(torch.ones_like(ref))
    assert z.grad is not None and ref.grad is not None
    torch.testing.assert_close(z.grad.double(), ref.grad, rtol=0, atol=4 * U32)
    with torch.no_grad():
        torch.testing.assert_close(Tanh()(z).double(), torch.tanh(ref), rtol=0, atol=2 * U32)
