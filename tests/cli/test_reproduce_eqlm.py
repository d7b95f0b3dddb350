"""``lander reproduce 6.2 .. 6.8 --scale smoke``: the chapter-6 tables through the CLI.

The IDs share one folder, as a user's would: 6.3 continues 6.2's grid, 6.4 tests what
6.3 chose, and so on. One Ray for the module.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from studies.reproduce.thesis import METRICS, thesis_data
from tests.cli.helpers import run_main
from tests.cli.test_reproduce import _grids

IDS = ("6.2", "6.3", "6.4", "6.5", "6.7", "6.8")
LABELS = {f"{label} ({unit})" if unit else label: key for key, (label, unit) in METRICS.items()}


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


@pytest.fixture(scope="module")
def out(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("reproduce")


def _reproduce(result_id: str, out: Path, capsys: pytest.CaptureFixture[str]) -> str:
    result = run_main(["reproduce", result_id, "--scale", "smoke", "--out", str(out)], capsys)
    assert result.code == 0, result.err
    written = (out / f"table_{result_id}.md").read_text()
    assert written in result.out
    return written


def _rows(grid: list[list[str]]) -> list[tuple[str, str, str, list[str]]]:
    """(agent, metric key, source, cells) of each row, the agent and metric carried down."""
    rows, agent, metric = [], "", ""
    for row in grid[1:]:
        agent = row[0] or agent
        metric = LABELS[row[1]] if row[1] else metric
        rows.append((agent, metric, row[2], row[3:]))
    return rows


@pytest.mark.parametrize("result_id", IDS)
def test_each_table_has_the_thesis_rows_of_the_data_and_ours(
    result_id: str, out: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    written = _reproduce(result_id, out, capsys)
    table = thesis_data().table(result_id)
    assert written.startswith(f"## Table {result_id} (thesis §{table.section}), smoke scale\n")
    assert "- scale: smoke (" in written
    grids = _grids(written)
    stats = list(table.statistics)
    assert grids[0][0] == ["agent", "metric", "source", *stats, "check"]
    rows = _rows(grids[0])
    thesis = {(a, m): cells for a, m, source, cells in rows if source == "thesis"}
    assert set(thesis) == {(r.column, r.metric) for r in table.rows}
    for (column, metric), cells in thesis.items():
        assert [float(c) for c in cells[: len(stats)]] == [
            table.value(column, metric, s) for s in stats
        ]
    ours = [(a, m, cells) for a, m, source, cells in rows if source.startswith("ours")]
    for _, _, cells in ours:
        assert all(float(c) == float(c) for c in cells[: len(stats)])  # numbers, none missing
    if result_id in ("6.2", "6.3"):
        # our front members are our own columns (the numbering is arbitrary), one row per
        # objective each, and the pooled rows
        members = {a for a, _, _ in ours if a.startswith("ours: ") and "pooled" not in a}
        assert members and all(
            {m for a, m, _ in ours if a == member} == set(table.metrics) for member in members
        )
        assert any("(carried on)" in source for *_, source, _ in rows)
    else:
        # every thesis column has our rows for every metric
        assert {(a, m) for a, m, _ in ours} >= set(thesis)
    if result_id == "6.4":
        # the pretrained row the thesis compares with is the EQLM agent's own pretraining
        # run (§6.3.3), named first, whichever run had the best training return
        seeds = re.search(r"^- seeds: pre (\d+), init", written, re.MULTILINE)
        assert seeds is not None, written
        first = next(src for a, _, src, _ in rows if a == "pretrained" and src != "thesis")
        assert first == f"ours: pretraining run {seeds.group(1)}, the EQLM agent's own"
    # every table says how many of its agents' test episodes touched down (the terminal
    # state of one the time limit ended is not a landing): 6.4 and 6.7 have two groups
    said = re.findall(
        r"^- [^\n]*: (\d+) of (\d+) test episodes touched down and (\d+) ended at the time limit",
        written,
        re.MULTILINE,
    )
    assert len(said) == (2 if result_id in ("6.4", "6.7") else 1), said
    assert all(int(landed) + int(cut) <= int(total) for landed, total, cut in said)
    if table.text:
        text = grids[1]
        assert text[0] == ["agent", "quantity", "source", "value", "check"]
        values = [float(r[3]) for r in text[1:] if r[2].startswith("thesis")]
        assert values == [r.value for r in table.text]
        # One row of ours per stated number; the glideslope's also under Eq. 4.5 as written.
        every = [r for r in text[1:] if r[2].endswith("every state (Eq. 4.5 as written)")]
        stated = {r.metric for r in table.text}
        assert len(every) == ("glideslope_satisfied" in stated)
        assert sum(r[2].startswith("ours") for r in text[1:]) == len(table.text) + len(every)


def _runs(out: Path) -> int:
    client = MlflowClient(f"sqlite:///{out / 'stores' / 'smoke' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("reproduce-6-smoke")
    assert experiment is not None
    return len(client.search_runs([experiment.experiment_id], max_results=50_000))


def test_rerunning_reuses_what_finished(out: Path, capsys: pytest.CaptureFixture[str]) -> None:
    first = {i: (out / f"table_{i}.md").read_text() for i in ("6.4", "6.8")}
    runs = _runs(out)
    for result_id, text in first.items():
        again = _reproduce(result_id, out, capsys)
        # the same numbers: everything but the provenance's wall time
        assert again.split("- wall time")[0] == text.split("- wall time")[0]
    assert _runs(out) == runs  # nothing trained or flown twice
