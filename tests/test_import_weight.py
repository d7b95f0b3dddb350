"""What a process loads before it does any work: ``lander``'s parser, a sweep's driver and
a Ray seed task import only what every one of their runs needs, so the commands that do
not train or record start fast and a worker starts its first seed task sooner."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = (
    "torch",
    "torch._dynamo",
    "mlflow",
    "optuna",
    "ray",
    "scipy.stats",
    "stable_baselines3",
    "cvxpy",
    "matplotlib",
)


def _loaded_after(statement: str) -> list[str]:
    """The HEAVY modules a fresh interpreter has loaded after ``statement``."""
    loaded = f"[m for m in {HEAVY!r} if m in sys.modules]"
    probe = f"import json, sys\n{statement}\nprint(json.dumps({loaded}))"
    done = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, timeout=300, check=True
    )
    return list(json.loads(done.stdout.strip().splitlines()[-1]))


@pytest.mark.parametrize(
    ("statement", "allowed"),
    [
        # The parser of every subcommand: `lander --help`, a bad option. Each command
        # imports its own libraries when it runs (torch: only those that train or fly).
        ("import cli.main; cli.main.build_parser()", ()),
        # ... and a command's options, parsed (`lander train`'s --device default among them)
        ("import cli.main; cli.main.build_parser().parse_command(['train', '--out', 'x'])", ()),
        # `lander reproduce` lists the IDs, and `lander reproduce BAD` refuses, from the
        # catalogue alone; the runners load when an ID runs.
        ("import cli.reproduce; cli.reproduce.listing()", ()),
        ("import studies.reproduce; studies.reproduce.check_request('4.4', 'smoke')", ()),
        # A seed task's module records to MLflow; torch loads when the task trains, and the
        # bootstrap over seeds is the driver's.
        ("import studies.worker", ("mlflow",)),
        # A sweep's driver asks Optuna and records to MLflow; only its workers train.
        ("from studies.engine import StudyDriver", ("mlflow", "optuna")),
        # A DQN run, checkpoints and all, makes no torch optimiser: the first one a
        # process makes imports torch._dynamo (about 1.5 s of a fresh worker).
        (
            "import tempfile; from agents.config import DQNConfig; from agents.dqn import "
            "DQNTrainer; from lander.config import make_config; DQNTrainer(DQNConfig("
            "hidden=(8,), batch_size=4), make_config('nominal', max_steps=40), [0, 1], 2)"
            ".run(checkpoint_dir=tempfile.mkdtemp(), checkpoint_every_steps=10)",
            ("torch",),
        ),
    ],
)
def test_a_fresh_process_loads_only_what_it_needs(statement: str, allowed: tuple[str, ...]):
    assert [m for m in _loaded_after(statement) if m not in allowed] == []


ALONE = """
import importlib, json, pkgutil, sys, warnings
warnings.simplefilter("ignore")
packages = sys.argv[1:]
names = sorted(
    m.name
    for p in packages
    for m in pkgutil.walk_packages(importlib.import_module(p).__path__, p + ".")
)
failed = {}
for name in names:
    for loaded in [m for m in sys.modules if m.split(".")[0] in packages]:
        del sys.modules[loaded]  # the project's modules only: libraries stay loaded
    try:
        importlib.import_module(name)
    except Exception as exc:
        failed[name] = f"{type(exc).__name__}: {exc}"
print(json.dumps({"modules": len(names), "failed": failed}))
"""


def test_every_module_imports_on_its_own():
    """A Ray worker imports a task's module first, before anything else of ours: each
    module must import alone, with none of the project loaded (a circular import that
    only works in one order would break a worker)."""
    packages = ["lander", "agents", "studies", "cli", "dashboards"]
    done = subprocess.run(
        [sys.executable, "-c", ALONE, *packages],
        capture_output=True,
        text=True,
        timeout=600,
        check=True,
    )
    found = json.loads(done.stdout.strip().splitlines()[-1])
    assert found["modules"] > 100  # the walk found the packages' modules
    assert found["failed"] == {}
