"""What the portable arithmetic level costs: each benchmark at the portable level and at
native dispatch (``LANDER_NUMERICS=native``), one ``--quick`` run each, in one invocation.

    python benchmarks/numerics_cost.py [--only NAME ...] [--json FILE]

Each benchmark runs as its own process, once per level; the two runs of a benchmark follow
each other, their order alternating from one benchmark to the next so that a machine that
slows down over the invocation does not favour one level. Every timing a benchmark's JSON
holds (a key with ``per_s``: higher is faster; ``_ms``, ``_s``, ``_hours``: lower is) is
shown at both levels with ``cost``, the native speed over the portable one (1.05: the
portable level is 5 % slower). The native runs are this CPU's own kernels (numpy's
AVX-512 groups where the CPU has them, torch's AVX512, MKL's AUTO path, and OpenBLAS's
kernel for this CPU: both runs start without the machine's OPENBLAS_CORETYPE and
OPENBLAS_L2_SIZE, as on a machine nobody configured).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from _common import machine, parser, write_json

HERE = Path(__file__).resolve().parent
#: name -> seconds a quick run may take.
BENCHMARKS = {
    "env_throughput": 300,
    "dqn_throughput": 600,
    "guidance": 300,
    "eqlm_update": 300,
    "eqlm_float32_drift": 600,
    "weight_change": 600,
    "grid_throughput": 600,
    "population": 900,
    "ppo_vec_env": 600,
    "dqn_vs_ppo": 900,
    "sweep_overhead": 600,
    "startup": 900,
}
LEVELS = ("portable", "native")
CLEARED = (
    "NPY_ENABLE_CPU_FEATURES",
    "NPY_DISABLE_CPU_FEATURES",
    "ATEN_CPU_CAPABILITY",
    "MKL_CBWR",
    "ONEDNN_MAX_CPU_ISA",
    "OPENBLAS_CORETYPE",
    "OPENBLAS_L2_SIZE",
    "LANDER_NUMERICS_REEXEC",
)


def timings(results: Any, prefix: str = "") -> dict[str, float]:
    """Every timing leaf of a benchmark's JSON, by its dotted path."""
    out: dict[str, float] = {}
    if isinstance(results, dict):
        for key, value in results.items():
            out.update(timings(value, f"{prefix}{key}."))
        return out
    name = prefix.rstrip(".")
    leaf = name.rsplit(".", 1)[-1]
    is_time = "per_s" in leaf or leaf.endswith(("_ms", "_s", "_hours", "_ms_per_agent"))
    if is_time and isinstance(results, int | float) and not isinstance(results, bool):
        out[name] = float(results)
    return out


def cost(name: str, portable: float, native: float) -> float | None:
    """Native speed over portable speed (> 1: the portable level is slower)."""
    if portable <= 0 or native <= 0:
        return None
    leaf = name.rsplit(".", 1)[-1]
    return portable / native if "per_s" not in leaf else native / portable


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
    args = p.parse_args()
    names = args.only or list(BENCHMARKS)
    rows: list[dict[str, Any]] = []
    runs: dict[str, dict[str, Any]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for i, name in enumerate(names):
            order = LEVELS if i % 2 == 0 else LEVELS[::-1]
            got = {}
            for level in order:
                print(f"== {name} at the {level} level", file=sys.stderr, flush=True)
                got[level] = run_one(name, level, Path(tmp), BENCHMARKS[name])
            runs[name] = got
            if any("error" in got[level] for level in LEVELS):
                continue
            port, nat = got["portable"]["timings"], got["native"]["timings"]
            for key in sorted(set(port) & set(nat)):
                rows.append(
                    {
                        "benchmark": name,
                        "metric": key,
                        "portable": port[key],
                        "native": nat[key],
                        "cost": cost(key, port[key], nat[key]),
                    }
                )
    print("\n| benchmark | metric | portable | native | cost |\n|---|---|---|---|---|")
    for r in rows:
        shown = "-" if r["cost"] is None else f"{r['cost']:.3f}"
        print(
            f"| {r['benchmark']} | {r['metric']} | {r['portable']:.4g} | {r['native']:.4g} "
            f"| {shown} |"
        )
    levels = {n: {lv: g.get("machine", {}) for lv, g in got.items()} for n, got in runs.items()}
    errors = {
        n: {lv: g["error"] for lv, g in got.items() if "error" in g} for n, got in runs.items()
    }
    errors = {n: e for n, e in errors.items() if e}
    write_json(
        args.json,
        {"machine": machine(), "rows": rows, "levels": levels, "errors": errors},
    )


if __name__ == "__main__":
    main()
