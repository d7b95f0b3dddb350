"""The study report: its sections, links, tables and figures, and its page in Chromium."""

import os
import re
import subprocess
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import optuna
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from cli.main import main
from dashboards.report import build_report, parallel_figure, study_storage, terminal_figure
from studies.engine import SweepOptions, run_sweep
from studies.errors import StudyError
from studies.spec import parse_spec
from tests.studies.test_pareto import KEYS, make_store

ARTIFACTS = Path(os.environ.get("LANDER_TEST_ARTIFACTS", "test-artifacts")).resolve()
CHROMIUM = Path("/usr/bin/chromium")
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
LABELS = {
    "mean xy-position (m)": "mean_xy_position_m",
    "max xy-position (m)": "max_xy_position_m",
    "mean xy-velocity (m/s)": "mean_xy_velocity_mps",
    "max xy-velocity (m/s)": "max_xy_velocity_mps",
    "mean z-velocity (m/s)": "mean_z_velocity_mps",
    "max z-velocity (m/s)": "max_z_velocity_mps",
    "mean fuel (kg)": "mean_fuel_kg",
    "max fuel (kg)": "max_fuel_kg",
}


class Tables(HTMLParser):
    """The tables of one section: rows of (text, href) cells, and its paragraphs."""

    def __init__(self, section: str) -> None:
        super().__init__()
        self.section, self.depth = section, 0
        self.tables: list[list[list[tuple[str, str | None]]]] = []
        self.after: list[list[str]] = []  # the paragraphs after each table
        self.cell: list[str] | None = None
        self.href: str | None = None
        self.para: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        if tag == "section":
            self.depth = 1 if a.get("id") == self.section else 0
        if not self.depth:
            return
        if tag == "table":
            self.tables.append([])
            self.after.append([])
        elif tag == "tr":
            self.tables[-1].append([])
        elif tag in ("td", "th"):
            self.cell, self.href = [], None
        elif tag == "a" and self.cell is not None:
            self.href = a.get("href")
        elif tag == "p" and self.tables:
            self.para = []

    def handle_endtag(self, tag):
        if not self.depth:
            return
        if tag in ("td", "th") and self.cell is not None:
            self.tables[-1][-1].append(("".join(self.cell).strip(), self.href))
            self.cell = None
        elif tag == "p" and self.para is not None:
            self.after[-1].append("".join(self.para))
            self.para = None
        elif tag == "section":
            self.depth = 0

    def handle_data(self, data):
        if self.cell is not None:
            self.cell.append(data)
        if self.para is not None:
            self.para.append(data)


def section_tables(page: str, section: str) -> Tables:
    parser = Tables(section)
    parser.feed(page)
    assert parser.tables, f"no table in section {section}"
    return parser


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


@pytest.fixture(scope="module")
def tiny_report(tiny_study, tmp_path_factory):
    out = tmp_path_factory.mktemp("report") / "report"
    return out, build_report("report-tiny", tiny_study.tracking_uri, out).read_text()


def test_report_sections_and_figures(tiny_study, tiny_report, tmp_path):
    out, page = tiny_report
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
    # The report folder holds the page and exactly the figures it shows, each a real PNG.
    figures = {
        "learning_curves.png",
        "parallel_coordinates.png",
        "importances.png",
        "terminal_states.png",
        "box_plots.png",
        "trajectory.png",
        "pareto.png",
    }
    assert {p.name for p in out.iterdir()} == {"index.html", *figures}
    assert sorted(images) == sorted(figures)
    for name in figures:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
        assert f'<section id="{name[:-4]}">' in page, name
    assert "http://" not in page.replace("http://127.0.0.1:5000", "")  # no external resources
    links = re.findall(r'href="([^"]+)"', page)
    assert links and all(link.endswith("?workflowType=machine_learning") for link in links)
    with pytest.raises(ValueError, match="available"):
        build_report("nope", tiny_study.tracking_uri, tmp_path / "x")
    assert not (tmp_path / "x").exists()


def _check_links(page: str, uri: str) -> int:
    """Every Pareto row's link is the run whose recorded metrics are the row's numbers."""
    client = MlflowClient(uri)
    rows = section_tables(page, "pareto_table").tables[0]
    header = [text for text, _ in rows[0]]
    assert header[0] == "Run ID"
    for row in rows[1:]:
        text, href = row[0]
        run_id = re.search(r"/runs/([0-9a-f]{32})\?", href).group(1)
        assert run_id.startswith(text)
        metrics = client.get_run(run_id).data.metrics
        for label, (cell, _) in zip(header, row, strict=True):
            if label in LABELS:
                assert float(cell) == pytest.approx(metrics[f"test_{LABELS[label]}"], abs=5e-4)
    return len(rows) - 1


def test_pareto_links_are_each_rows_own_run(tiny_study, tiny_report, tmp_path):
    assert _check_links(tiny_report[1], tiny_study.tracking_uri) >= 1
    uri, _, excluded = make_store(tmp_path)
    page = build_report("grid", uri, tmp_path / "report").read_text()
    assert _check_links(page, uri) >= 3
    for run_id in excluded:  # never shown, never linked
        assert run_id[:8] not in page
    assert "Study: 3 complete trials, 12 seed runs" in page


def test_every_test_table_ends_with_a_reward_hacking_line(tiny_study, tiny_report):
    parsed = section_tables(tiny_report[1], "test_tables")
    assert len(parsed.tables) == 1 + 3  # all trials, then one per trial
    client = MlflowClient(tiny_study.tracking_uri)
    seeds = client.search_runs(["1"], "tags.`lander.kind` = 'seed'")
    every = pd.concat(
        pd.read_parquet(client.download_artifacts(r.info.run_id, "test_episodes.parquet"))
        for r in seeds
    )
    landed, truncated = int(every["landed"].sum()), int(every["truncated"].sum())
    for after in parsed.after:
        assert after[-1].startswith("reward hacking: "), after
    assert parsed.after[0][-1].startswith(
        f"reward hacking: {landed} of {len(every)} reached r_z <= 0, {truncated} truncated"
    )
    header = [text for text, _ in parsed.tables[0][0]]
    assert header[:2] == ["Trial", "Seeds"]
    assert "mean xy-position (m)" in header and "success rate" in header
    assert not [h for h in header if "_" in h]  # labels, not metric keys


def test_grid_report_speaks_of_cells(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    exp = client.create_experiment("g", artifact_location=(tmp_path / "a").as_uri())
    rng = np.random.default_rng(1)
    for p in range(2):
        for i in range(2):
            for s in range(2):
                run = client.create_run(
                    exp,
                    tags={
                        "lander.kind": "cell",
                        "lander.pretrain": str(p),
                        "lander.init": str(i),
                        "lander.seed": str(s),
                    },
                )
                for key in KEYS:
                    for stat in ("mean", "max"):
                        value = float(rng.uniform(1, 10))
                        client.log_metric(run.info.run_id, f"test_{stat}_{key}", value)
                client.set_terminated(run.info.run_id, "FINISHED")
    page = build_report("g", uri, tmp_path / "r").read_text()
    assert "8 finished cells" in page and "2 pretraining runs x 2 initialisations x 2 seeds" in page
    assert "trials" not in page and "0/0" not in page
    parsed = section_tables(page, "test_tables")
    header = [text for text, _ in parsed.tables[0][0]]
    assert header[:3] == ["Pre. Run", "Init. Run", "Seeds"]
    assert len(parsed.tables[0]) == 1 + 4  # one row per (pretrain, init) pair
    assert parsed.after[0][-1].startswith("reward hacking: not recorded")
    pareto = [text for text, _ in section_tables(page, "pareto_table").tables[0][0]]
    assert pareto[:4] == ["Run ID", "Pre. Run", "Init. Run", "Seed"]


def test_storage_from_a_masked_tag_takes_the_users_password(monkeypatch):
    monkeypatch.delenv("LANDER_STORAGE_PASSWORD", raising=False)
    masked = "postgresql://u:***@h/db"
    assert study_storage(masked, "postgresql://u:pw@h/db") == "postgresql://u:pw@h/db"
    with pytest.raises(StudyError, match="needs a password"):
        study_storage(masked, None)
    # A password left in a tag is never used.
    with pytest.raises(StudyError, match="needs a password"):
        study_storage("postgresql://u:secret@h/db", None)
    assert study_storage("sqlite:////a.db", "sqlite:////b.db") == "sqlite:////b.db"
    assert study_storage("sqlite:////a.db", None) == "sqlite:////a.db"


def _overlaps(fig) -> list[tuple[str, str]]:
    fig.canvas.draw()
    renderer = fig.canvas.get_renderer()
    boxes = []
    for ax in fig.axes:
        for label in [*ax.get_xticklabels(), *ax.get_yticklabels()]:
            if label.get_visible() and label.get_text():
                boxes.append((label.get_text(), label.get_window_extent(renderer)))
    return [
        (a, b)
        for i, (a, box_a) in enumerate(boxes)
        for b, box_b in boxes[i + 1 :]
        if box_a.overlaps(box_b)
    ]


def test_terminal_state_figure_has_no_overlapping_tick_labels():
    rng = np.random.default_rng(0)
    frame = pd.DataFrame(
        {"xy_position_m": rng.uniform(0, 2000, 40), "z_velocity_mps": rng.uniform(80, 110, 40)}
    )
    assert _overlaps(terminal_figure(frame, "trial 1")) == []


def test_parallel_coordinates_draw_no_line_white(tmp_path):
    study = optuna.create_study(storage=f"sqlite:///{tmp_path}/o.db", study_name="s")
    for k in range(8):
        study.enqueue_trial({"lr": 10.0 ** (-4 + k / 3)})
    study.optimize(lambda t: (t.suggest_float("lr", 1e-5, 1.0, log=True) - 0.01) ** 2, 8)
    fig = parallel_figure(study)
    from matplotlib.collections import LineCollection

    fig.canvas.draw()  # maps each line's loss to its colour
    lines = [
        c
        for ax in fig.axes
        for c in ax.collections
        if isinstance(c, LineCollection) and c.get_array() is not None
    ]
    colours = np.concatenate([c.get_edgecolor() for c in lines])
    lightness = colours[:, :3].mean(axis=1)
    assert len(colours) == 8 and lightness.max() < 0.75


def test_report_renders_in_headless_chromium(tiny_study, tmp_path):
    if not CHROMIUM.is_file():
        pytest.skip("chromium not installed; run `make system-deps`")
    out = tmp_path / "report"
    argv = ["report", "--experiment", "report-tiny", "--tracking-uri", tiny_study.tracking_uri]
    assert main([*argv, "--out", str(out)]) == 0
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
    dom = subprocess.run(
        [
            str(CHROMIUM),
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
            str(CHROMIUM),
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
