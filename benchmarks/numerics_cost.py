"""What the portable arithmetic level costs: each benchmark at the portable level and at
native dispatch (``LANDER_NUMERICS=native``), one ``--quick`` run each, in one invocation.

    python benchmarks/numerics_cost.py [--only NAME ...] [--pairs N] [--json FILE]

Each benchmark runs as its own process, once per level; the two runs of a benchmark follow
each other, their order alternating from one pair to the next so that a machine that slows
down over the invocation does not favour one level. Every timing a benchmark's JSON holds
(a key with ``per_s`` or ``speedup``: higher is faster; ``_ms``, ``_s``, ``_hours``,
``_s_per_``: lower is) is shown at both levels with ``cost``, the native speed over the
portable one (1.05: the portable level is 5 % slower). With ``--pairs N`` each benchmark
runs N times per level, alternating, and the cost is the median over the pairs. The native
runs are this CPU's own kernels (numpy's AVX-512 groups where the CPU has them, torch's
AVX512, MKL's AUTO path, and OpenBLAS's kernel for this CPU: both runs start without the
machine's OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE, as on a machine nobody configured).
"""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import machine, parser, write_json

from lander import numerics

HERE = Path(__file__).resolve().parent
#: name -> seconds a quick run may take. Not here: weight_change.py (Figure 6.10's weight
#: norms, no timing) and the long studies (seed_waves, pruning, pbt_vs_tpe: their quick
#: modes check mechanisms, tens of minutes each).
BENCHMARKS = {
    "env_throughput": 300,
    "dqn_throughput": 600,
    "guidance": 300,
    "eqlm_update": 300,
    "eqlm_float32_drift": 600,
    "grid_throughput": 600,
    "population": 900,
    "ppo_vec_env": 600,
    "dqn_vs_ppo": 900,
    "sweep_overhead": 600,
    "startup": 900,
}
LEVELS = ("portable", "native")
CLEARED = (*numerics.VARIABLES, "OPENBLAS_L2_SIZE", "LANDER_NUMERICS_REEXEC")


def timings(results: Any, prefix: str = "") -> dict[str, float]:
    """Every timing leaf of a benchmark's JSON, by its dotted path."""
    out: dict[str, float] = {}
    if isinstance(results, dict):
        for key, value in results.items():
            out.update(timings(value, f"{prefix}{key}."))
        return out
    name = prefix.rstrip(".")
    leaf = name.rsplit(".", 1)[-1]
    faster = "per_s" in leaf or "speedup" in leaf
    is_time = faster or "_s_per_" in leaf or leaf.endswith(("_ms", "_s", "_hours", "_per_agent"))
    if is_time and isinstance(results, int | float) and not isinstance(results, bool):
        out[name] = float(results)
    return out


def cost(name: str, portable: float, native: float) -> float | None:
    """Native speed over portable speed (> 1: the portable level is slower)."""
    if portable <= 0 or native <= 0:
        return None
    leaf = name.rsplit(".", 1)[-1]
    faster = "per_s" in leaf or "speedup" in leaf  # higher is faster
    return native / portable if faster else portable / native


def run_one(name: str, level: str, folder: Path, limit: int) -> dict[str, Any]:
    out = folder / f"{name}.{level}.json"
    # As on a machine nobody configured: each level sets its own variables (the portable
    # one OpenBLAS's Haswell kernels too; native lets OpenBLAS pick for this CPU).
    env = {k: v for k, v in os.environ.items() if k not in CLEARED}
    env["LANDER_NUMERICS"] = level
    started = time.perf_counter()
    done = subprocess.run(
        [sys.executable, str(HERE / f"{name}.py"), "--quick", "--json", str(out)],
        env=env,
        cwd=HERE,
        capture_output=True,
        text=True,
        timeout=limit,
    )
    wall = time.perf_counter() - started
    if done.returncode != 0:
        tail = done.stderr.strip().splitlines()[-1:] or ["(no output)"]
        return {"error": f"exit {done.returncode}: {tail[0]}", "wall_s": wall}
    results = json.loads(out.read_text())
    return {"timings": timings(results), "machine": results.get("machine"), "wall_s": wall}


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--only", nargs="+", choices=sorted(BENCHMARKS), help="these benchmarks")
    p.add_argument(
        "--pairs",
        type=int,
        default=1,
        help="runs per level of each benchmark (the cost shown: the median over the pairs)",
    )
    args = p.parse_args()
    names = args.only or list(BENCHMARKS)
    rows: list[dict[str, Any]] = []
    runs: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        turn = 0
        for name in names:
            runs[name] = []
            for _ in range(args.pairs):
                order = LEVELS if turn % 2 == 0 else LEVELS[::-1]
                turn += 1
                got = {}
                for level in order:
                    print(f"== {name} at the {level} level", file=sys.stderr, flush=True)
                    got[level] = run_one(name, level, Path(tmp), BENCHMARKS[name])
                runs[name].append(got)
            pairs = [g for g in runs[name] if not any("error" in g[lv] for lv in LEVELS)]
            if not pairs:
                continue
            keys = set.intersection(
                *(set(g["portable"]["timings"]) & set(g["native"]["timings"]) for g in pairs)
            )
            for key in sorted(keys):
                port = [g["portable"]["timings"][key] for g in pairs]
                nat = [g["native"]["timings"][key] for g in pairs]
                costs = [c for a, b in zip(port, nat, strict=True) if (c := cost(key, a, b))]
                rows.append(
                    {
                        "benchmark": name,
                        "metric": key,
                        "portable": statistics.median(port),
                        "native": statistics.median(nat),
                        "cost": statistics.median(costs) if costs else None,
                        "costs": costs,
                    }
                )
    print("\n| benchmark | metric | portable | native | cost (pairs) |\n|---|---|---|---|---|")
    for r in rows:
        each = ", ".join(f"{c:.2f}" for c in r["costs"])
        shown = (
            "-"
            if r["cost"] is None
            else f"{r['cost']:.3f}" + (f" ({each})" if len(r["costs"]) > 1 else "")
        )
        print(
            f"| {r['benchmark']} | {r['metric']} | {r['portable']:.4g} | {r['native']:.4g} "
            f"| {shown} |"
        )
    levels = {n: {lv: g[0][lv].get("machine", {}) for lv in LEVELS} for n, g in runs.items()}
    errors = {
        n: [g[lv]["error"] for g in got for lv in LEVELS if "error" in g[lv]]
        for n, got in runs.items()
    }
    errors = {n: e for n, e in errors.items() if e}
    write_json(
        args.json,
        {
            "machine": machine(),
            "pairs": args.pairs,
            "rows": rows,
            "levels": levels,
            "errors": errors,
        },
    )


if __name__ == "__main__":
    main()
