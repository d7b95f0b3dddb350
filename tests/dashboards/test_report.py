"""The study report of a tiny study, rendered in headless Chromium (Debian's package)."""

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest

from dashboards.report import build_report
from studies.cli import main
from studies.engine import SweepOptions, run_sweep
from studies.spec import parse_spec

ARTIFACTS = Path(os.environ.get("LANDER_TEST_ARTIFACTS", "test-artifacts")).resolve()
CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]


def chromium() -> str:
    """Debian's chromium, installed on first use (apt) when it is missing."""
    found = shutil.which("chromium")
    if found is None:
        subprocess.run(["apt-get", "update", "-q"], check=True, capture_output=True)
        subprocess.run(
            ["apt-get", "install", "-y", "-q", "chromium"],
            check=True,
            capture_output=True,
            env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
        )
        found = shutil.which("chromium")
    assert found, "chromium could not be installed"
    return found


@pytest.fixture(scope="module")
def tiny_study(tmp_path_factory, local_ray):
    root = tmp_path_factory.mktemp("study")
    spec = parse_spec(
        {
            "name": "report-tiny",
            "kind": "tpe",
            "seeds": 2,
            "episodes": 6,
            "test_episodes": 4,
            "loss": "area",
            "n_trials": 3,
            "agent": {
                "preset": "untuned",
                "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
            },
            "search_space": {"lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}},
            "sampler": {"n_startup_trials": 2},
            "bootstrap": {"n_resamples": 500},
            "parallel": {"trials_in_flight": 2, "seeds_per_task": 2},
        }
    )
    return run_sweep(spec, SweepOptions(root=root))


def test_report_sections_and_figures(tiny_study, tmp_path):
    out = tmp_path / "report"
    index = build_report("report-tiny", tiny_study.tracking_uri, out)
    page = index.read_text()
    for section in (
        "learning_curves",
        "parallel_coordinates",
        "importances",
        "terminal_states",
        "box_plots",
        "trajectory",
        "pareto",
        "pareto_table",
        "test_tables",
    ):
        assert f'id="{section}"' in page, section
    images = re.findall(r'<img src="([^"]+)"', page)
    assert len(images) >= 7 and all((out / name).stat().st_size > 2000 for name in images)
    assert "http://" not in page.replace("http://127.0.0.1:5000", "")  # no external resources
    assert "#/experiments/" in page  # links to the MLflow runs
    with pytest.raises(ValueError, match="available"):
        build_report("nope", tiny_study.tracking_uri, tmp_path / "x")


def test_report_renders_in_headless_chromium(tiny_study, tmp_path):
    out = tmp_path / "report"
    assert (
        main(
            [
                "report",
                "--experiment",
                "report-tiny",
                "--tracking-uri",
                tiny_study.tracking_uri,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    page = (out / "index.html").read_text()
    probe = page.replace(
        "</body>",
        (
            "<script>window.addEventListener('load', () => {"
            "const imgs = [...document.images];"
            "const ok = imgs.filter(i => i.complete && i.naturalWidth > 0).length;"
            "document.body.setAttribute('data-images', ok + '/' + imgs.length);"
            "const n = document.querySelectorAll('section').length;"
            "document.body.setAttribute('data-sections', n);"
            "});</script></body>"
        ),
    )
    (out / "probe.html").write_text(probe)
    browser = chromium()
    dom = subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'profile'}",
            "--virtual-time-budget=10000",
            "--dump-dom",
            (out / "probe.html").as_uri(),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    ).stdout
    loaded, total = re.search(r'data-images="(\d+)/(\d+)"', dom).groups()
    assert int(total) >= 7 and loaded == total
    assert int(re.search(r'data-sections="(\d+)"', dom).group(1)) >= 9
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    shot = ARTIFACTS / "report_screenshot.png"
    subprocess.run(
        [
            browser,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={tmp_path / 'profile2'}",
            f"--screenshot={shot}",
            "--window-size=1200,2400",
            (out / "index.html").as_uri(),
        ],
        capture_output=True,
        timeout=120,
        check=True,
    )
    assert shot.stat().st_size > 10_000
