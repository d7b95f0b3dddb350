"""Helpers shared by the benchmark scripts: repeats, medians, JSON output.

Importing it puts the benchmark at the arithmetic level it asks for (:mod:`lander.numerics`:
portable unless ``LANDER_NUMERICS=native``). A script loads numpy before this module, too
early for the level's variables, so the first import starts the script again with them set
(once); ``machine()`` records the level in force.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import time
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

with warnings.catch_warnings():  # numpy came first: said here by starting again instead
    warnings.simplefilter("ignore", RuntimeWarning)
    from lander import numerics
numerics.reexec_at_level()


def parser(description: str) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--quick", action="store_true", help="short run (CI-sized)")
    p.add_argument("--repeats", type=int, default=None, help="timed repeats (median reported)")
    p.add_argument("--json", type=Path, default=None, help="write the results to this file")
    return p


def median_rate(fn: Callable[[], int], repeats: int) -> float:
    """Median over ``repeats`` of (units done by ``fn``) / (seconds it took)."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        units = fn()
        rates.append(units / (time.perf_counter() - t0))
    return statistics.median(rates)


def median_learn_rate(model: Any, steps: int, repeats: int) -> float:
    """Median env steps/s of ``repeats`` further ``model.learn(steps)`` calls (SB3)."""
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        model.learn(total_timesteps=steps, reset_num_timesteps=False)
        rates.append(steps / (time.perf_counter() - t0))
    return statistics.median(rates)


def machine() -> dict[str, Any]:
    """The host and the arithmetic in force (level, CPU, kernels, library versions)."""
    level = numerics.in_force(load_torch=True)
    return {
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
        "cpu": level.cpu,
        "numerics": level.mode,
        "simd": level.simd(),
        "libraries": level.libraries(),
    }


def start_local_ray(cpus: int) -> None:
    """A local Ray of ``cpus`` CPUs on loopback whose workers run at the driver's priority.

    Ray lowers its workers' priority by 15 (``worker_niceness``), so on a shared machine
    any other process of normal priority (a test run, an editor's linter) takes their CPU
    first and a timed study slows down by whatever else runs. The benchmarks time the
    workers, so they start them at the driver's niceness."""
    import ray

    os.environ.setdefault("RAY_worker_niceness", "0")
    ray.init(
        address="local",
        include_dashboard=False,
        num_cpus=cpus,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
    )


RUN_FILE = "run.json"
"""What a finished run of a long benchmark leaves in its folder (``--root --resume``)."""


def add_root_options(p: argparse.ArgumentParser) -> None:
    """``--root DIR`` (keep the stores there) and ``--resume`` (keep its finished runs)."""
    p.add_argument(
        "--root",
        type=Path,
        default=None,
        help="keep the stores in this new or empty folder (default: a temporary one, removed)",
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="with --root: keep the runs an earlier invocation finished there, redo the rest",
    )


def check_root(p: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """Refuse ``--resume`` without ``--root``, and a used ``--root`` without ``--resume``."""
    if args.resume and args.root is None:
        p.error("--resume needs --root (the folder of the runs to keep)")
    used = args.root is not None and args.root.exists() and any(args.root.iterdir())
    if used and not args.resume:
        # Stored studies would resume (nothing to run) and time nothing.
        p.error(f"--root {args.root}: not empty; allowed: a new or empty folder, or --resume")


def resumed_or_run(folder: Path, run: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """The run an earlier invocation finished in ``folder`` (its ``run.json``), or
    ``run()`` done now from a clean folder. A run killed half-way starts again: its wall
    time would otherwise count only the part after the resume."""
    done = folder / RUN_FILE
    if done.exists():
        print(f"== {folder.name}: finished by an earlier invocation ({done})", flush=True)
        result: dict[str, Any] = json.loads(done.read_text())
        return result
    shutil.rmtree(folder, ignore_errors=True)
    result = run()
    partial = done.with_suffix(".part")
    partial.write_text(json.dumps(result, indent=2))
    partial.replace(done)
    return result


def write_json(path: Path | None, results: dict[str, Any]) -> None:
    text = json.dumps(results, indent=2, sort_keys=True)
    print(text)
    if path is not None:
        path.write_text(text + "\n")
