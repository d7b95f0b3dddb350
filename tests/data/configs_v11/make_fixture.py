"""Make the configuration fixture of tests/lander/test_configmodel.py with the code of
commit 866fcf4 (configs were dataclasses then).

Usage (from the repository root, with the project's virtual environment)::

    mkdir /tmp/old && git archive 866fcf4 | tar -x -C /tmp/old
    .venv/bin/python tests/data/configs_v11/make_fixture.py /tmp/old

Writes ``<kind>_run.json`` (the ``run.json`` of a one-episode ``lander train`` of each
agent kind) and ``envs.json`` (``EnvConfig.to_dict()`` of every scenario, and of one with
integer overrides) as the old code wrote them.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
RUNS = {
    "dqn": [
        *("untuned", "--agent", "batch_size=16", "--agent", "hidden=[16,16]"),
        *("--env", "tmax_xy_n=7000"),
    ],
    "ppo": [
        *("ppo-default", "--agent", "n_steps=128", "--agent", "batch_size=32"),
        *("--agent", "net_arch=[16,16]"),
    ],
    "sb3_dqn": ["sb3-dqn", "--agent", "batch_size=16", "--agent", "hidden=[16,16]"],
}
ENVS = """
import json, sys
from lander.config import SCENARIOS, make_config
out = {s: make_config(s).to_dict() for s in SCENARIOS}
out["changed+kappa=5,tmax_xy_n=11000"] = make_config("changed", kappa=5, tmax_xy_n=11000).to_dict()
json.dump(out, sys.stdout, indent=1)
"""


def old_python(old: Path, *args: str) -> str:
    env = {"PYTHONPATH": str(old), "PATH": "/usr/bin:/bin"}
    done = subprocess.run(
        [sys.executable, *args], cwd=old, env=env, capture_output=True, text=True, check=True
    )
    return done.stdout


def main(old: Path) -> None:
    cli = "import sys; from cli.main import main; sys.exit(main(sys.argv[1:]))"
    with tempfile.TemporaryDirectory() as tmp:
        for name, (preset, *extra) in RUNS.items():
            out = Path(tmp) / name
            args = ["--episodes", "1", "--seeds", "0", "--test-episodes", "0", "--out", str(out)]
            old_python(old, "-c", cli, "train", "--preset", preset, *args, *extra)
            shutil.copy(out / "run.json", HERE / f"{name}_run.json")
    envs = json.loads(old_python(old, "-c", ENVS))
    (HERE / "envs.json").write_text(json.dumps(envs, indent=1))


if __name__ == "__main__":
    main(Path(sys.argv[1]))
