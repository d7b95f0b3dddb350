"""What a fresh ``lander`` process pays before its work: imports and a new tracking store.

    python benchmarks/startup.py [--quick] [--repeats N] [--json FILE]

- ``lander --help`` in a new interpreter, against the same with torch imported first (what
  every command paid while the parser's modules imported torch);
- opening a new SQLite tracking store (``studies.stores.open_tracking``, timed inside a new
  interpreter, MLflow already imported): a copy of the cached migrated template, against
  MLflow building the schema itself (the cache made unwritable);
- without ``--quick``: ``lander reproduce 4.4 --scale smoke`` from nothing (a new folder,
  a local Ray started and stopped by the command), the cold smoke run the test suite's
  shared Ray does not show; against the same with each of Ray's workers importing
  ``torch._dynamo`` first (a ``sitecustomize`` on PYTHONPATH), which is what making
  torch's RMSprop cost each worker before the DQN trainer made it only when asked for.

Each figure is the median over --repeats runs.
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _common import machine, parser, write_json

ROOT = Path(__file__).resolve().parents[1]
LANDER = [sys.executable, "-c", "import sys; from cli.main import main; sys.exit(main())"]
WITH_TORCH = [
    sys.executable,
    "-c",
    "import torch, sys; from cli.main import main; sys.exit(main())",
]
OPEN_STORE = """
import sys, time
import mlflow.tracking
from studies.stores import open_tracking
t = time.perf_counter()
open_tracking(sys.argv[1])
print(time.perf_counter() - t)
"""


#: The baseline's ``sitecustomize``; every Python process of the run imports it (they
#: inherit PYTHONPATH), and Ray's workers act on it.
PRELOAD_DYNAMO = """
import sys
if "default_worker.py" in " ".join(sys.orig_argv):
    import torch._dynamo
"""


def _env(*paths: Path, **extra: str) -> dict[str, str]:
    pythonpath = os.pathsep.join([*map(str, paths), str(ROOT)])
    return {**os.environ, "PYTHONPATH": pythonpath, "RAY_worker_niceness": "0", **extra}


def wall(argv: list[str], env: dict[str, str], cwd: Path) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, env=env, cwd=cwd, check=True, capture_output=True, timeout=600)
    return time.perf_counter() - t0


def store_open(tmp: Path, cache: Path, name: str) -> float:
    done = subprocess.run(
        [sys.executable, "-c", OPEN_STORE, f"sqlite:///{tmp / name}"],
        env=_env(XDG_CACHE_HOME=str(cache)),
        check=True,
        capture_output=True,
        text=True,
        timeout=600,
    )
    return float(done.stdout.strip().splitlines()[-1])


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    args = p.parse_args()
    repeats = args.repeats or (3 if args.quick else 5)
    results: dict[str, object] = {"machine": machine(), "repeats": repeats}
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        help_s = [wall([*LANDER, "--help"], _env(), tmp) for _ in range(repeats)]
        torch_s = [wall([*WITH_TORCH, "--help"], _env(), tmp) for _ in range(repeats)]
        results["help_s"] = statistics.median(help_s)
        results["help_with_torch_s"] = statistics.median(torch_s)
        cache, blocked = tmp / "cache", tmp / "blocked"
        blocked.write_text("")  # a file: the cache folder cannot be made
        store_open(tmp, cache, "warm.db")  # builds the template
        copied = [store_open(tmp, cache, f"c{i}.db") for i in range(repeats)]
        built = [store_open(tmp, blocked, f"b{i}.db") for i in range(repeats)]
        results["new_store_copied_s"] = statistics.median(copied)
        results["new_store_built_s"] = statistics.median(built)
        if not args.quick:
            preload = tmp / "preload"
            preload.mkdir()
            (preload / "sitecustomize.py").write_text(PRELOAD_DYNAMO)
            smoke, dynamo = [], []
            for i in range(repeats):  # interleaved, so that load changes hit both alike
                for label, runs, paths in (("s", smoke, ()), ("d", dynamo, (preload,))):
                    out = tmp / f"smoke-{label}{i}"
                    argv = [*LANDER, "reproduce", "4.4", "--scale", "smoke", "--out", str(out)]
                    runs.append(wall(argv, _env(*paths, XDG_CACHE_HOME=str(cache)), tmp))
            results["smoke_4_4_cold_s"] = statistics.median(smoke)
            results["smoke_4_4_cold_dynamo_first_s"] = statistics.median(dynamo)
            results["smoke_4_4_cold_runs_s"] = smoke
            results["smoke_4_4_cold_dynamo_first_runs_s"] = dynamo
        results["runs"] = {"help_s": help_s, "help_with_torch_s": torch_s}
        results["store_runs"] = {"copied_s": copied, "built_s": built}
    write_json(args.json, results)


if __name__ == "__main__":
    main()
