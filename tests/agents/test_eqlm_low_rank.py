"""Eq. 6.5's P kept as its factors U V^T: the same updates as the N x N forms."""

from __future__ import annotations

import numpy as np

from agents.eqlm import (
    UpdateReport,
    eqlm_update,
    eqlm_update_literal,
    eqlm_update_low_rank,
    init_thesis,
    init_thesis_low_rank,
    repeat_agents,
)

A, N, M, K = 3, 41, 6, 9


def _start(seed: int):
    rng = np.random.default_rng(seed)
    beta0 = rng.normal(size=(A, N, M))
    H0, T0 = rng.normal(size=(A, 80, N)), rng.normal(size=(A, 80, M))
    return rng, beta0, init_thesis(beta0, H0, T0), init_thesis_low_rank(beta0, H0, T0)


def test_the_factors_are_eq_6_5s_p_and_update_as_the_literal_form():
    rng, beta0, P, low = _start(0)
    np.testing.assert_allclose(low.full(), P, rtol=0, atol=1e-12 * np.abs(P).max())
    beta_ref, beta = beta0.copy(), beta0.copy()
    for _ in range(20):
        H, T = rng.normal(size=(A, K, N)), rng.normal(size=(A, K, M))
        P, beta_ref = eqlm_update_literal(P, beta_ref, H, T)
        eqlm_update_low_rank(low, beta, H, T)
        scale = np.abs(P).max()
        np.testing.assert_allclose(low.full(), P, rtol=0, atol=1e-8 * scale)
        np.testing.assert_allclose(beta, beta_ref, rtol=0, atol=1e-8 * np.abs(beta_ref).max())


def test_the_factored_and_the_general_update_agree():
    rng, beta0, P, low = _start(1)
    beta_gen, beta = beta0.copy(), beta0.copy()
    for _ in range(50):
        H, T = rng.normal(size=(A, K, N)), rng.normal(size=(A, K, M))
        P, beta_gen = eqlm_update(P, beta_gen, H, T, symmetric=False)
        eqlm_update_low_rank(low, beta, H, T)
    np.testing.assert_allclose(low.full(), P, rtol=0, atol=1e-8 * np.abs(P).max())
    np.testing.assert_allclose(beta, beta_gen, rtol=0, atol=1e-8 * np.abs(beta_gen).max())


def test_a_broken_agent_is_reported_and_left_as_it_was():
    rng, beta0, _, low = _start(2)
    beta = beta0.copy()
    H, T = rng.normal(size=(A, K, N)), rng.normal(size=(A, K, M))
    H[1, 0, 0] = np.nan
    U_before, beta_before = low.U.copy(), beta.copy()
    report = UpdateReport({})
    eqlm_update_low_rank(low, beta, H, T, report)
    assert report.failed == {1: "non-finite features or targets"}
    np.testing.assert_array_equal(low.U[1], U_before[1])
    np.testing.assert_array_equal(beta[1], beta_before[1])
    assert not np.array_equal(beta[0], beta_before[0]) and np.isfinite(low.U).all()


def test_the_factors_do_not_share_memory_with_the_betas_they_start_from():
    _, beta0, _, low = _start(3)
    assert not np.shares_memory(low.U, beta0)
    forks = repeat_agents(low, 2)
    assert forks.U.shape == (2 * A, N, M)
    np.testing.assert_array_equal(forks.full()[1], low.full()[0])
