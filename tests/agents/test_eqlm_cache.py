"""EQLM's memory features: each row computed once, whatever draws it, and shared by agents
with one network (agents.eqlm_agent.MemoryFeatures)."""

from __future__ import annotations

import numpy as np
import torch

from agents.eqlm_agent import (
    CACHE_CHUNK,
    EQLMAgents,
    EQLMConfig,
    MemoryFeatures,
    features,
    network_groups,
    random_memory,
)
from agents.qnet import forward, init_params

SIZES = [7, 300, 200, 300, 27]  # Table 6.1


def _network(seed: int) -> list[torch.Tensor]:
    return init_params(SIZES, [np.random.default_rng(seed)])


def test_a_rows_numbers_do_not_depend_on_the_rows_drawn_with_it_or_before():
    """Rows computed in another company round otherwise (a product's rows depend on how
    many there are): the cache computes whole chunks, so a row's company never matters."""
    memory = random_memory(3 * CACHE_CHUNK + 17, seed=0)
    net = _network(1)
    rng = np.random.default_rng(2)
    seen: dict[int, tuple[np.ndarray, np.float32]] = {}
    for size in (1, 2, 3, 5, 8, 13, 40, 64):
        cache = MemoryFeatures(memory, net[:-2], net)  # fresh: nothing computed before
        rows = np.concatenate([[5, len(memory) - 1], rng.integers(0, len(memory), size)])
        h, q = cache.take(rows[None])
        for j, r in enumerate(rows.tolist()):
            if r in seen:
                assert np.array_equal(seen[r][0], h[0, j]) and seen[r][1] == q[0, j]
            seen[r] = (h[0, j], q[0, j])


def test_a_row_holds_the_networks_outputs_for_it():
    memory = random_memory(CACHE_CHUNK + 5, seed=3)
    net = _network(4)
    cache = MemoryFeatures(memory, net[:-2], net)
    rows = np.array([[0, 7, CACHE_CHUNK + 4]])
    h, q = cache.take(rows)
    obs = torch.from_numpy(memory.obs[rows].astype(np.float32))
    nxt = torch.from_numpy(memory.next_obs[rows].astype(np.float32))
    np.testing.assert_allclose(h, features(net[:-2], obs)[..., :-1], rtol=0, atol=1e-6)
    with torch.no_grad():
        want_q = forward(net, nxt).amax(dim=2).numpy()
    np.testing.assert_allclose(q, want_q, rtol=1e-5, atol=1e-5)


def test_agents_with_one_network_share_it_and_others_do_not():
    a, b = _network(5), _network(6)
    batch = [torch.cat([x, x, y, x]) for x, y in zip(a, b, strict=True)]
    assert network_groups(batch[:-2], batch) == [0, 0, 2, 0]
    other_target = [torch.cat([x, x, x, y]) for x, y in zip(a, b, strict=True)]
    assert network_groups(batch[:-2], other_target) == [0, 0, 2, 3]


def test_an_update_sees_the_targets_the_networks_give():
    """The cached update's (H, T) against targets_for on the same transitions."""
    memory = random_memory(600, seed=7)
    net = [torch.cat([p, p]) for p in _network(8)]
    agents = EQLMAgents.from_pretrained(
        net, net, EQLMConfig(n_init=50), memory, memory, memory, [0, 1], [0, 1]
    )
    recent = memory.take(np.array([[0, 1, 2, 3], [4, 5, 6, 7]]))
    draws = [(memory, np.array([[10, 500, 11], [599, 10, 3]]))]
    H, T = agents._cached_targets(recent, draws, None)
    parts = [recent, memory.take(draws[0][1])]
    batch = tuple(np.concatenate([p[j] for p in parts], axis=1) for j in range(5))
    H_ref, T_ref = agents.targets_for(batch)
    np.testing.assert_allclose(H, H_ref, rtol=0, atol=1e-6)
    np.testing.assert_allclose(T, T_ref, rtol=1e-5, atol=1e-5)
