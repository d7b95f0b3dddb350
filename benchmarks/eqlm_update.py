"""Time of one EQLM update: gain form vs the literal thesis form, and batched agents.

    python benchmarks/eqlm_update.py [--quick] [--json FILE]

The 300-200-300 network of Table 6.1: N = 300 hidden units plus the bias, k = 40
transitions per update, m = 27 actions, one thread (one core); float64, and float32 P
(``EQLMConfig.precision``) measured in the same run. The drift summary: beta and P of a
float32 P against float64 after the same updates (open loop: the same H and T for both;
the closed-loop drift over whole grid cells is benchmarks/eqlm_float32_drift.py).

The factored form of an Eq. 6.5 agent (``agents.eqlm.eqlm_update_low_rank``, P = U V^T of
rank m) is timed for one agent and per agent in batches of 8, 64 and 512, beside the
general form it replaces (``eqlm_update(..., symmetric=False)`` on the full P) for one
agent and 8: ``low_rank_ms``, ``low_rank_b{8,64,512}_ms_per_agent``, ``general_ms``,
``general_b8_ms_per_agent``.
"""

from __future__ import annotations

import functools
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.eqlm import (
    eqlm_update,
    eqlm_update_literal,
    eqlm_update_low_rank,
    init_regularised,
    init_thesis_low_rank,
)
from agents.eqlm_agent import features, random_memory, split_network
from agents.qnet import init_params

N, K, M = 301, 40, 27
#: Updates of the drift summary: about a grid cell's (1000 episodes of ~200 steps, one
#: update every 4 steps).
DRIFT_UPDATES = 50_000


def problem(batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    h0 = np.tanh(rng.normal(size=(batch, 2000, N)))
    P, beta = init_regularised(h0, rng.normal(size=(batch, 2000, M)))
    H = np.tanh(rng.normal(size=(batch, K, N)))
    T = rng.normal(size=(batch, K, M))
    return P, beta, H, T


def drift(updates: int) -> dict[str, Any]:
    """beta and P of a float32 P against float64 after ``updates`` identical updates.

    H holds the features of a Glorot-initialised Table 6.1 network on random-policy states
    (correlated, as a network's features are, unlike random numbers), T random targets.
    """
    rng = np.random.default_rng(1)
    mem = random_memory(20_000, seed=1)
    hidden, _ = split_network(init_params([mem.obs.shape[1], 300, 200, 300, M], [rng]))
    feats = features(hidden, torch.from_numpy(mem.obs[None].astype(np.float32)))[0]
    P, beta = init_regularised(feats[:3000], rng.normal(size=(3000, M)))
    P32, b32 = P.astype(np.float32), beta.copy()
    for _ in range(updates):
        H, T = feats[rng.integers(0, len(feats), K)], rng.normal(size=(K, M))
        eqlm_update(P, beta, H, T, inplace=True)
        eqlm_update(P32, b32, H, T, inplace=True)
    e64, e32 = np.linalg.eigvalsh(P), np.linalg.eigvalsh(P32.astype(np.float64))
    return {
        "drift_updates": updates,
        "drift_beta_rel_f32": float(np.linalg.norm(b32 - beta) / np.linalg.norm(beta)),
        "drift_P_rel_f32": float(np.linalg.norm(P32 - P) / np.linalg.norm(P)),
        "drift_P_f32_symmetric": bool(np.array_equal(P32, P32.T)),
        "drift_P_f64_min_over_max_eigenvalue": float(e64[0] / e64[-1]),
        "drift_P_f32_min_over_max_eigenvalue": float(e32[0] / e32[-1]),
    }


def low_rank_timings(repeats: int, quick: bool) -> dict[str, float]:
    """ms per agent of the factored update (batches of 1, 8, 64, 512) and of the general
    form on the full P (1 and 8 agents), Eq. 6.5 agents on random features."""
    out: dict[str, float] = {}
    rng = np.random.default_rng(2)
    for batch in (1, 8, 64, 512):
        beta0 = rng.normal(size=(batch, N, M)) * 0.1
        H0 = np.tanh(rng.normal(size=(batch, 1000, N)))
        low = init_thesis_low_rank(beta0, H0, rng.normal(size=(batch, 1000, M)))
        beta = beta0.copy()
        H = np.tanh(rng.normal(size=(batch, K, N)))
        T = rng.normal(size=(batch, K, M))
        inner = max(1, 200 // batch)
        ms = median_ms(functools.partial(eqlm_update_low_rank, low, beta, H, T), repeats, inner)
        out["low_rank_ms" if batch == 1 else f"low_rank_b{batch}_ms_per_agent"] = ms / batch
        if batch <= 8:
            P, b = np.ascontiguousarray(low.full()), beta0.copy()
            full = functools.partial(eqlm_update, P, b, H, T, symmetric=False, inplace=True)
            general = median_ms(full, repeats, 20)
            out["general_ms" if batch == 1 else f"general_b{batch}_ms_per_agent"] = general / batch
        if quick and batch >= 64:
            break
    return out


def median_ms(fn: Callable[[], object], repeats: int, inner: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner * 1e3)
    return statistics.median(times)


def paired_ms(
    f64: Callable[[], object], f32: Callable[[], object], repeats: int, inner: int
) -> tuple[float, float, float]:
    """Medians of float64 and float32 timings taken turn about, and the median of each
    turn's float64 / float32 ratio (what a busy machine's load leaves comparable)."""
    pairs = [(median_ms(f64, 1, inner), median_ms(f32, 1, inner)) for _ in range(repeats)]
    return (
        statistics.median(a for a, _ in pairs),
        statistics.median(b for _, b in pairs),
        statistics.median(a / b for a, b in pairs),
    )


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    repeats = args.repeats or (3 if args.quick else 7)
    P, beta, H, T = (x[0] for x in problem(1, rng))
    gain = median_ms(lambda: eqlm_update(P, beta, H, T), repeats, 50)
    P1, b1 = P.copy(), beta.copy()
    P2, b2 = P.astype(np.float32), beta.copy()
    gain_inplace, gain_inplace_f32, gain_ratio = paired_ms(
        lambda: eqlm_update(P1, b1, H, T, inplace=True),
        lambda: eqlm_update(P2, b2, H, T, inplace=True),
        repeats,
        50,
    )
    literal = median_ms(lambda: eqlm_update_literal(P, beta, H, T), repeats, 5)
    results: dict[str, Any] = {
        **low_rank_timings(repeats, args.quick),
        "machine": machine(),
        "repeats": repeats,
        "gain_ms": gain,
        "gain_inplace_ms": gain_inplace,
        "literal_ms": literal,
        "literal_vs_gain": literal / gain,
        "gain_inplace_ms_f32": gain_inplace_f32,
        "gain_inplace_f64_over_f32": gain_ratio,
    }
    for batch in (64, 512):
        if args.quick and batch == 512:
            batch_inner, batch_repeats = 1, 2
        else:
            batch_inner, batch_repeats = (3, repeats) if batch == 64 else (1, max(3, repeats // 2))
        Pb, bb, Hb, Tb = (
            problem(batch, rng)
            if batch == 64
            else (
                np.broadcast_to(P, (batch, N, N)).copy(),
                np.broadcast_to(beta, (batch, N, M)).copy(),
                np.broadcast_to(H, (batch, K, N)).copy(),
                np.broadcast_to(T, (batch, K, M)).copy(),
            )
        )

        P32, b32 = Pb.astype(np.float32), bb.copy()

        def update(Pb=Pb, bb=bb, Hb=Hb, Tb=Tb) -> None:
            eqlm_update(Pb, bb, Hb, Tb, inplace=True)

        def update32(P32=P32, b32=b32, Hb=Hb, Tb=Tb) -> None:
            eqlm_update(P32, b32, Hb, Tb, inplace=True)

        t64, t32, ratio = paired_ms(update, update32, batch_repeats, batch_inner)
        results[f"batched_{batch}_ms_per_agent"] = t64 / batch
        results[f"batched_{batch}_ms_per_agent_f32"] = t32 / batch
        results[f"batched_{batch}_f64_over_f32"] = ratio
        del Pb, bb, Hb, Tb, P32, b32
    results.update(drift(200 if args.quick else DRIFT_UPDATES))
    results["thesis_i7_ms"] = 5.06
    results["thesis_jetson_nano_ms"] = 47.5
    write_json(args.json, results)


if __name__ == "__main__":
    main()
