"""EQLM: gain form vs the literal thesis form, initialisations, stability, Algorithm 3."""

import numpy as np
import pytest

from agents.dqn import DQNTrainer
from agents.eqlm import (
    EQLMError,
    UpdateReport,
    eqlm_update,
    eqlm_update_literal,
    init_regularised,
    init_thesis,
)
from agents.eqlm_agent import EQLMAgents, EQLMConfig, agent_test_tables, run_online
from lander.config import make_config

from .conftest import eqlm_memories, slow_descent_env
from .test_dqn import SMALL


def _features(rng, k, n):
    h = np.tanh(rng.normal(size=(k, n)))
    h[:, -1] = 1.0
    return h


def test_gain_form_equals_the_literal_form():
    rng = np.random.default_rng(0)
    n, k, m = 301, 40, 27
    P, beta = init_regularised(_features(rng, 3000, n), rng.normal(size=(3000, m)))
    Pl, bl = P.copy(), beta.copy()
    worst = 0.0
    for _ in range(300):  # the two forms part by rounding only, which grows slowly
        H, T = _features(rng, k, n), rng.normal(size=(k, m))
        P, beta = eqlm_update(P, beta, H, T)
        Pl, bl = eqlm_update_literal(Pl, bl, H, T)
        worst = max(worst, np.abs(beta - bl).max() / np.abs(bl).max())
    assert worst < 1e-9
    np.testing.assert_allclose(P, Pl, rtol=0, atol=1e-9 * np.abs(Pl).max())


def test_regularised_init_tracks_the_ridge_solution():
    rng = np.random.default_rng(1)
    n, m, gamma_bar = 30, 4, 1e-3
    H0, T0 = _features(rng, 200, n), rng.normal(size=(200, m))
    P, beta = init_regularised(H0, T0, gamma_bar)
    Hs, Ts = [H0], [T0]
    for _ in range(50):
        H, T = _features(rng, 10, n), rng.normal(size=(10, m))
        P, beta = eqlm_update(P, beta, H, T)
        Hs.append(H)
        Ts.append(T)
    Ha, Ta = np.concatenate(Hs), np.concatenate(Ts)
    ridge = np.linalg.solve(np.eye(n) / gamma_bar + Ha.T @ Ha, Ha.T @ Ta)
    np.testing.assert_allclose(beta, ridge, rtol=1e-8, atol=1e-10)


def test_twenty_thousand_updates_stay_finite_and_positive_definite():
    rng = np.random.default_rng(2)
    n, k, m = 40, 8, 5
    P, beta = init_regularised(_features(rng, 100, n), rng.normal(size=(100, m)))
    for _ in range(20_000):
        P, beta = eqlm_update(P, beta, _features(rng, k, n), rng.normal(size=(k, m)))
    assert np.isfinite(P).all() and np.isfinite(beta).all()
    # Symmetric to rounding: exactly on some CPUs' BLAS, to a few last bits on others.
    np.testing.assert_allclose(P, P.T, rtol=0, atol=1e-12 * np.abs(P).max())
    assert np.linalg.eigvalsh(P).min() > 0


def test_thesis_init_reproduces_beta0_on_its_batch():
    rng = np.random.default_rng(3)
    n, m = 50, 6
    H, T = _features(rng, 300, n), rng.normal(size=(300, m))
    beta0 = rng.normal(size=(n, m))
    P0 = init_thesis(beta0, H, T)
    np.testing.assert_allclose(P0 @ H.T @ T, beta0, rtol=1e-8, atol=1e-8)
    # The general (non-symmetric) gain form matches the literal form from this P0 too.
    Hn, Tn = _features(rng, 10, n), rng.normal(size=(10, m))
    a = eqlm_update(P0, beta0, Hn, Tn, symmetric=False)
    b = eqlm_update_literal(P0, beta0, Hn, Tn)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-8, atol=1e-9 * np.abs(y).max())
    with pytest.raises(EQLMError, match="rank"):
        init_thesis(beta0, np.zeros((300, n)), T)


def test_batched_agents_equal_one_by_one_and_a_bad_agent_is_isolated():
    rng = np.random.default_rng(4)
    n, k, m, a = 31, 8, 5, 4
    inits = [init_regularised(_features(rng, 100, n), rng.normal(size=(100, m))) for _ in range(a)]
    P = np.stack([p for p, _ in inits])
    beta = np.stack([b for _, b in inits])
    H = np.stack([_features(rng, k, n) for _ in range(a)])
    T = rng.normal(size=(a, k, m))
    T[2, 0, 0] = np.nan  # agent 2 is broken
    report = UpdateReport({})
    Pb, bb = eqlm_update(P, beta, H, T, report=report)
    assert report.failed == {2: "non-finite features or targets"}
    np.testing.assert_array_equal(Pb[2], P[2])
    for i in (0, 1, 3):
        Pi, bi = eqlm_update(P[i], beta[i], H[i], T[i])
        np.testing.assert_allclose(Pb[i], Pi, rtol=1e-13, atol=1e-16)
        np.testing.assert_allclose(bb[i], bi, rtol=1e-13, atol=1e-13)


def test_shape_errors():
    with pytest.raises(EQLMError, match="shapes"):
        eqlm_update(np.eye(5), np.zeros((5, 2)), np.zeros((3, 4)), np.zeros((3, 2)))


def _agents(init="regularised", update_seeds=(0, 1), hidden=(16, 12), observation="shaped"):
    env = make_config("disturbed", observation=observation)
    trainer = DQNTrainer(SMALL.replace(hidden=hidden), env, [0, 1], 2)
    trainer.run()
    mem, rand, demo = eqlm_memories(trainer, env)
    params = [p.detach().clone() for p in trainer.params]
    config = EQLMConfig(init=init, n_init=100, gamma=SMALL.gamma)
    return EQLMAgents.from_pretrained(
        params,
        trainer.target,
        config,
        mem,
        rand,
        demo,
        init_seeds=[5, 6],
        update_seeds=list(update_seeds),
    ), env


def test_algorithm_3_is_deterministic_and_learns_online():
    a1, env = _agents()
    beta0 = a1.beta.copy()
    f1 = run_online(a1, env, 2, env_seeds=[10, 11])
    a2, _ = _agents()
    f2 = run_online(a2, env, 2, env_seeds=[10, 11])
    np.testing.assert_array_equal(a1.beta, a2.beta)
    assert f1.equals(f2) and len(f1) == 4
    assert not np.allclose(a1.beta, beta0)  # the output layer moved online
    frozen, _ = _agents()
    before = frozen.beta.copy()
    run_online(frozen, env, 1, env_seeds=[10, 11], learn=False)
    np.testing.assert_array_equal(frozen.beta, before)


def test_thesis_init_agents_run():
    # Eq. 6.5 needs rank(H^T T) = m: at least m - 1 = 26 units in the last hidden layer,
    # and inputs that do not saturate tanh (the raw state is scaled, the shaped one not).
    with pytest.raises(EQLMError, match="rank"):
        _agents(init="thesis")
    agents, env = _agents(init="thesis", hidden=(32, 64), observation="raw")
    assert not agents.symmetric
    frame = run_online(agents, env, 1, env_seeds=[3, 4])
    assert np.isfinite(frame["fuel_kg"]).all() and not agents.failed


def test_inplace_update_equals_the_copying_one_and_isolates_nan():
    rng = np.random.default_rng(5)
    n, k, m, a = 21, 6, 4, 3
    inits = [init_regularised(_features(rng, 50, n), rng.normal(size=(50, m))) for _ in range(a)]
    P = np.ascontiguousarray(np.stack([p for p, _ in inits]))
    beta = np.ascontiguousarray(np.stack([b for _, b in inits]))
    H = np.stack([_features(rng, k, n) for _ in range(a)])
    H[1, 2, 3] = np.inf
    T = rng.normal(size=(a, k, m))
    want_P, want_b = eqlm_update(P, beta, H, T)
    P_before = P.copy()
    got_P, got_b = eqlm_update(P, beta, H, T, inplace=True)
    assert got_P is P and got_b is beta  # the caller's own arrays, not views chained on them
    np.testing.assert_array_equal(got_P, want_P)
    np.testing.assert_array_equal(got_b, want_b)
    np.testing.assert_array_equal(P[1], P_before[1])  # the broken agent is untouched
    for bad_P, bad_beta in ((P.transpose(0, 2, 1), beta), (P, beta.astype(np.float32))):
        with pytest.raises(EQLMError, match="inplace"):  # not contiguous; beta not float64
            eqlm_update(bad_P, bad_beta, H, T, inplace=True)


def test_online_test_episodes_with_the_terminal_descent():
    agents, _ = _agents()
    env = slow_descent_env()
    frame = run_online(agents, env, 1, env_seeds=[1, 2], terminal_descent=True)
    # These barely trained agents reach the hand-over too fast for 12 kN to stop: no plan
    # exists, and the lander falls freely to the ground (landed, at over 5 m/s, no success).
    assert (frame["guidance_status"] == "infeasible").all()
    assert frame["landed"].all() and (frame["z_velocity_mps"] > 5.0).all()
    assert not frame["success"].any()
    tables = agent_test_tables(frame)
    assert set(tables) == {0, 1} and "fuel (kg)" in tables[0].index
    with pytest.raises(ValueError, match="handover"):
        run_online(agents, make_config("disturbed"), 1, [1, 2], terminal_descent=True)


def test_weight_change_study(tmp_path):
    from agents.weight_change import plot_weight_change, weight_change_study

    frame = weight_change_study(runs=1, steps=3, hidden=(8, 8, 8))
    assert set(frame["method"]) == {"eqlm", "rmsprop_lr=1e-05", "rmsprop_lr=0.0001"}
    assert len(frame) == 9 and (frame["norm"] > 0).all()
    fast = frame[frame.method == "rmsprop_lr=0.0001"]["norm"].to_numpy()
    slow = frame[frame.method == "rmsprop_lr=1e-05"]["norm"].to_numpy()
    assert (fast > slow).all()  # ten times the learning rate moves beta further
    png = plot_weight_change(frame, tmp_path / "w.png")
    assert png.stat().st_size > 1000


def test_landing_seeds_keep_the_stored_arithmetic_under_scheme_1():
    from agents.eqlm_agent import landing_seed

    assert landing_seed(7, 3, scheme=1) == 700_024  # 7 * 100_003 + 3, as stored studies had
    new = {landing_seed(s, e) for s in range(3) for e in range(1, 4)}
    assert len(new) == 9 and 700_024 not in new
    assert landing_seed(7, 3) == landing_seed(7, 3, scheme=2) != landing_seed(3, 7)
