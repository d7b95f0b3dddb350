"""A first sweep in a fresh folder shows progress bars and our lines only: the libraries'
INFO lines (MLflow creating its tables, Optuna creating the study, Ray starting) stay out
of the way of the bars."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

LANDER = Path(sys.executable).parent / "lander"
SPEC = Path(__file__).parent / "specs" / "b-tpe-tiny.toml"
LIBRARY_INFO = re.compile(
    r"INFO mlflow|INFO alembic|\[I \d{4}-\d\d-\d\d [\d:,.]+\]|INFO worker\.py|"
    r"Started a local Ray instance|Creating initial MLflow database tables|Downloading artifacts"
)


def test_a_first_sweep_shows_no_library_info_lines(tmp_path: Path) -> None:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    done = subprocess.run(
        [str(LANDER), "sweep", str(SPEC), "--root", str(tmp_path / "runs")],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert re.search(r"sweep: 100%\|.*\| 2/2 ", done.stderr), done.stderr[-3000:]
    noise = [line for line in re.split(r"[\r\n]", done.stderr) if LIBRARY_INFO.search(line)]
    assert noise == [], noise
