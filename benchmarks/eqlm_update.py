"""Time of one EQLM update: gain form vs the literal thesis form, and batched agents.

    python benchmarks/eqlm_update.py [--quick] [--json FILE]

The 300-200-300 network of Table 6.1: N = 300 hidden units plus the bias, k = 40
transitions per update, m = 27 actions, float64, one thread (one core).
"""

from __future__ import annotations

import statistics
import time

import numpy as np
import torch
from _common import machine, parser, write_json

from agents.eqlm import eqlm_update, eqlm_update_literal, init_regularised

N, K, M = 301, 40, 27


def problem(batch: int, rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    h0 = np.tanh(rng.normal(size=(batch, 2000, N)))
    P, beta = init_regularised(h0, rng.normal(size=(batch, 2000, M)))
    H = np.tanh(rng.normal(size=(batch, K, N)))
    T = rng.normal(size=(batch, K, M))
    return P, beta, H, T


def median_ms(fn, repeats: int, inner: int) -> float:  # type: ignore[no-untyped-def]
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(inner):
            fn()
        times.append((time.perf_counter() - t0) / inner * 1e3)
    return statistics.median(times)


def main() -> None:
    args = parser(__doc__.splitlines()[0]).parse_args()
    torch.set_num_threads(1)
    rng = np.random.default_rng(0)
    repeats = args.repeats or (3 if args.quick else 7)
    P, beta, H, T = (x[0] for x in problem(1, rng))
    gain = median_ms(lambda: eqlm_update(P, beta, H, T), repeats, 50)
    P1, b1 = P.copy(), beta.copy()
    gain_inplace = median_ms(lambda: eqlm_update(P1, b1, H, T, inplace=True), repeats, 50)
    literal = median_ms(lambda: eqlm_update_literal(P, beta, H, T), repeats, 5)
    results = {
        "machine": machine(),
        "repeats": repeats,
        "gain_ms": gain,
        "gain_inplace_ms": gain_inplace,
        "literal_ms": literal,
        "literal_vs_gain": literal / gain,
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

        def update(Pb=Pb, bb=bb, Hb=Hb, Tb=Tb) -> None:  # type: ignore[no-untyped-def]
            eqlm_update(Pb, bb, Hb, Tb, inplace=True)

        total = median_ms(update, batch_repeats, batch_inner)
        results[f"batched_{batch}_ms_per_agent"] = total / batch
    results["thesis_i7_ms"] = 5.06
    results["thesis_jetson_nano_ms"] = 47.5
    write_json(args.json, results)


if __name__ == "__main__":
    main()
