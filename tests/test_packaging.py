"""The wheel is built as Python packaging expects today: an SPDX license expression and the
license file inside, and no deprecation warning from the build backend (setuptools stops
building a `project.license` table in 2027)."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_the_wheel_carries_its_license_without_a_deprecation(tmp_path) -> None:
    done = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-v",
         "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
        timeout=300,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    log = done.stdout + done.stderr
    assert "DeprecationWarning" not in log, [ln for ln in log.splitlines() if "Deprecat" in ln]
    (wheel,) = tmp_path.glob("lander_studies-*.whl")
    with zipfile.ZipFile(wheel) as z:
        metadata = next(n for n in z.namelist() if n.endswith(".dist-info/METADATA"))
        fields = z.read(metadata).decode().split("\n\n", 1)[0].splitlines()
        assert "License-Expression: MIT" in fields
        licenses = [n for n in z.namelist() if n.endswith("licenses/LICENSE")]
        assert licenses and b"MIT License" in z.read(licenses[0])


def test_the_pre_commit_hook_runs_make_lint_and_lint_holds_the_habits() -> None:
    import tomllib

    import yaml

    root = Path(__file__).resolve().parents[1]
    config = yaml.safe_load((root / ".pre-commit-config.yaml").read_text())
    (hook,) = [h for repo in config["repos"] for h in repo["hooks"]]
    assert hook["entry"] == "make lint" and hook["pass_filenames"] is False
    assert "\nlint:" in (root / "Makefile").read_text()
    project = tomllib.loads((root / "pyproject.toml").read_text())
    assert project["tool"]["mypy"]["disallow_untyped_defs"] is True
    lint = project["tool"]["ruff"]["lint"]
    assert "C90" in lint["select"] and lint["mccabe"]["max-complexity"] <= 19
