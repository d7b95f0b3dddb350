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
