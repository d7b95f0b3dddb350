"""What a process loads before it does any work: ``lander``'s parser and a Ray seed task
import only what every one of their runs needs, so the commands that do not train or
record start fast and a worker starts its first seed task sooner."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("mlflow", "optuna", "ray", "scipy.stats", "stable_baselines3", "cvxpy", "matplotlib")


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
        # imports its own libraries when it runs.
        ("import cli.main; cli.main.build_parser()", ()),
        # `lander reproduce` lists the IDs, and `lander reproduce BAD` refuses, from the
        # catalogue alone; the runners load when an ID runs.
        ("import cli.reproduce; cli.reproduce.listing()", ()),
        ("import studies.reproduce; studies.reproduce.check_request('4.4', 'smoke')", ()),
        # A seed task records to MLflow; the bootstrap over seeds is the driver's.
        ("import studies.worker", ("mlflow",)),
    ],
)
def test_a_fresh_process_loads_only_what_it_needs(statement: str, allowed: tuple[str, ...]):
    assert [m for m in _loaded_after(statement) if m not in allowed] == []
