"""EQLM with a float32 P (``EQLMConfig.precision``), the device option, and their errors.

Tolerances: float32 rounds to a relative u = 2^-24 (6e-8). P is rounded once per update
and those errors add up like a random walk, so after n updates P and beta sit about
u * sqrt(n) from float64 (measured here: 2e-7 to 1e-6 for n = 300 on the Table 6.1 sizes);
the tests allow 20 u sqrt(n), about 2e-5. A float16 P (u = 2^-11) would be 1e-3 away.
"""

import numpy as np
import pytest
import torch

from agents.config import AgentConfigError
from agents.eqlm import EQLMError, eqlm_update, init_regularised
from agents.eqlm_agent import EQLMAgents, EQLMConfig, random_memory, run_online
from agents.qnet import init_params
from lander.config import make_config

U32 = 2.0**-24


def _features(rng, k, n):
    h = np.tanh(rng.normal(size=(k, n)))
    h[:, -1] = 1.0
    return h


def _updates(n_updates, n=301, k=40, m=27, seed=0):
    """float64 and float32-P copies of one agent after the same ``n_updates`` updates."""
    rng = np.random.default_rng(seed)
    P, beta = init_regularised(_features(rng, 3000, n), rng.normal(size=(3000, m)))
    P32, b32 = P.astype(np.float32), beta.copy()
    for _ in range(n_updates):
        H, T = _features(rng, k, n), rng.normal(size=(k, m))
        eqlm_update(P, beta, H, T, inplace=True)
        eqlm_update(P32, b32, H, T, inplace=True)
    return (P, beta), (P32, b32)


def _rel(a, b):
    return np.linalg.norm(np.asarray(a, np.float64) - b) / np.linalg.norm(b)


def test_a_float32_P_stays_exactly_symmetric_and_positive_definite():
    _, (P32, b32) = _updates(3000, n=40, k=8, m=5)
    assert P32.dtype == np.float32 and b32.dtype == np.float64
    np.testing.assert_array_equal(P32, P32.T)
    assert np.linalg.eigvalsh(P32.astype(np.float64)).min() > 0


def test_a_float32_P_agrees_with_float64_over_a_short_run():
    n_updates = 300
    (P, beta), (P32, b32) = _updates(n_updates)
    tolerance = 20 * U32 * np.sqrt(n_updates)
    assert _rel(b32, beta) < tolerance
    assert _rel(P32, P) < tolerance
    assert _rel(P32, P) > U32 / 2  # P really was float32 (float64 would agree to 1e-16)


def test_resymmetrise_removes_a_kernels_asymmetry():
    # A batched product on an accelerator need not give (i, j) and (j, i) the same bits;
    # resymmetrise (the default off the CPU) makes P exactly symmetric again.
    rng = np.random.default_rng(1)
    n, k, m = 30, 6, 4
    P, beta = init_regularised(_features(rng, 100, n), rng.normal(size=(100, m)))
    skew = rng.normal(size=(n, n)) * 1e-6 * np.abs(P).max()
    P = (P + skew - skew.T).astype(np.float32)
    H, T = _features(rng, k, n), rng.normal(size=(k, m))
    fixed, _ = eqlm_update(P, beta, H, T, resymmetrise=True)
    np.testing.assert_array_equal(fixed, fixed.T)
    as_computed, _ = eqlm_update(P, beta, H, T, resymmetrise=False)
    assert not np.array_equal(as_computed, as_computed.T)
    # On the CPU the default leaves P - W^T W as computed (it is symmetric by itself).
    np.testing.assert_array_equal(eqlm_update(P, beta, H, T)[0], as_computed)


def test_a_float32_P_refuses_the_non_symmetric_downdate():
    rng = np.random.default_rng(2)
    P, beta = init_regularised(_features(rng, 50, 10), rng.normal(size=(50, 3)))
    H, T = _features(rng, 4, 10), rng.normal(size=(4, 3))
    with pytest.raises(EQLMError, match="symmetric"):
        eqlm_update(P.astype(np.float32), beta, H, T, symmetric=False)


def _agents(config: EQLMConfig, n: int = 2) -> EQLMAgents:
    mem = random_memory(1500, seed=0)
    params = init_params([7, 32, 64, 27], [np.random.default_rng([7, i]) for i in range(n)])
    target = [p.clone() for p in params]
    return EQLMAgents.from_pretrained(
        params, target, config, mem, mem, mem, list(range(n)), list(range(10, 10 + n))
    )


def _fly(agents: EQLMAgents, episodes: int = 1):
    frame = run_online(agents, make_config("disturbed", observation="raw"), episodes, [3, 4])
    return frame, np.asarray(agents.beta), np.asarray(agents.P)


def test_a_float32_agent_flies_its_first_episode_as_the_float64_one():
    ref, beta, _ = _fly(_agents(EQLMConfig(n_init=300)))
    f32 = _agents(EQLMConfig(n_init=300, precision="float32"))
    frame, beta32, P32 = _fly(f32)
    assert P32.dtype == np.float32
    np.testing.assert_array_equal(P32, np.swapaxes(P32, 1, 2))
    n_updates = int(frame["episode_steps"].max()) // 4
    assert _rel(beta32, beta) < 20 * U32 * np.sqrt(n_updates)
    assert frame.equals(ref)  # the same actions: rounding has not flipped one yet


def test_the_device_code_path_flies_like_the_numpy_one_on_the_cpu():
    ref, beta, P = _fly(_agents(EQLMConfig(n_init=300)))
    on_device = _agents(EQLMConfig(n_init=300))
    on_device.to_device("cpu")  # tensors, as on an accelerator
    assert isinstance(on_device.beta, torch.Tensor) and isinstance(on_device.P, torch.Tensor)
    frame, beta_t, P_t = _fly(on_device)
    assert frame.equals(ref)
    # torch's and numpy's products may sum in another order: float64 rounding only.
    np.testing.assert_allclose(beta_t, beta, rtol=0, atol=1e-9 * np.abs(beta).max())
    np.testing.assert_allclose(P_t, P, rtol=0, atol=1e-9 * np.abs(P).max())
    np.testing.assert_allclose(P_t, np.swapaxes(P_t, 1, 2), rtol=0, atol=1e-12 * np.abs(P_t).max())


@pytest.mark.parametrize(
    ("fields", "expected"),
    [
        (
            {"precision": "float16"},
            "precision = 'float16' is invalid; allowed: 'float64' or 'float32'",
        ),
        (
            {"precision": "float32", "init": "thesis"},
            "precision = 'float32' is invalid; allowed: 'float64' with init = 'thesis'",
        ),
        ({"device": "tpu"}, "device = 'tpu' is invalid; allowed: 'cpu', 'cuda' or 'mps'"),
        ({"device": "mps"}, "device = 'mps' is invalid; allowed: 'cpu' or 'cuda' with precision"),
    ],
)
def test_a_config_error_is_one_line_naming_the_field(fields, expected):
    with pytest.raises(AgentConfigError) as info:
        EQLMConfig(**fields)
    assert str(info.value).startswith(expected) and "\n" not in str(info.value)


def test_a_device_this_machine_lacks_is_one_line_naming_what_it_has():
    here = (
        ["cpu"]
        + ["cuda"] * torch.cuda.is_available()
        + ["mps"] * (torch.backends.mps.is_available())
    )
    missing = "mps" if "mps" not in here else "cuda"  # no machine has both
    with pytest.raises(AgentConfigError) as info:
        _agents(EQLMConfig(n_init=300, device=missing, precision="float32"))
    message = str(info.value)
    assert message == (
        f"device = {missing!r} is not available on this machine; available: "
        + ", ".join(repr(d) for d in here)
    )
