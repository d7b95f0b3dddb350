"""Running the ``lander`` command in tests, and checking that it changed nothing."""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path

import pytest

from cli.main import main


@dataclass
class Outcome:
    code: int
    out: str
    err: str

    @property
    def error_lines(self) -> list[str]:
        """stderr's non-empty lines (argparse's usage block included, were it printed)."""
        return [ln for ln in self.err.splitlines() if ln.strip()]


def run_main(argv: list[str], capsys: pytest.CaptureFixture[str]) -> Outcome:
    """``lander ARGV`` in this process (argparse's SystemExit becomes the exit code)."""
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 2
    captured = capsys.readouterr()
    return Outcome(int(code), captured.out, captured.err)


def tree_state(root: Path) -> dict[str, str]:
    """Every file and folder under ``root`` with a hash of its content."""
    state: dict[str, str] = {}
    if not root.exists():
        return state
    for dirpath, dirnames, filenames in os.walk(root):
        for d in dirnames:
            state[os.path.relpath(os.path.join(dirpath, d), root) + "/"] = "dir"
        for f in filenames:
            path = os.path.join(dirpath, f)
            digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
            state[os.path.relpath(path, root)] = digest
    return state


def write_pickled_demos(path: Path) -> None:
    """A file with every array of a demonstration file, its observations pickled objects."""
    import numpy as np

    z = np.zeros(1)
    obs = np.array([{"a": 1}], dtype=object)
    np.savez(path, obs=obs, action=z, reward=z, next_obs=z, terminated=z, metadata=np.array("{}"))


SHAPED_DEMOS = Path(__file__).parents[1] / "data" / "dqn_regression_v1" / "demos.npz"
"""A demonstration file of the shaped state (5 components), 27 actions at tmax_xy_n = 5 kN."""


def write_altered_demos(path: Path, obs: float | None = None, action: int | None = None) -> None:
    """:data:`SHAPED_DEMOS` with its first observation set to ``obs``, or ``action`` added to
    every action."""
    import numpy as np

    with np.load(SHAPED_DEMOS) as data:
        arrays = {name: data[name].copy() for name in data.files}
    if obs is not None:
        arrays["obs"][0, 0] = obs
    if action is not None:
        arrays["action"] = arrays["action"] + action
    np.savez(path, **arrays)
