"""Helpers shared by the benchmark scripts: repeats, medians, JSON output."""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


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
    return {
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "processor": platform.processor() or platform.machine(),
    }


def write_json(path: Path | None, results: dict[str, Any]) -> None:
    text = json.dumps(results, indent=2, sort_keys=True)
    print(text)
    if path is not None:
        path.write_text(text + "\n")
