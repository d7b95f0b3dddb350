"""``lander reproduce 6.9`` and ``6.10`` at smoke scale, as typed: the file, its heading,
the thesis's numbers or statement from the data, the shape of ours (never our values)."""

from __future__ import annotations

from pathlib import Path

import pytest

from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.eqlm_timing import CLAUSES, STARTS
from studies.reproduce.thesis import thesis_data
from tests.cli.helpers import run_main
from tests.cli.test_reproduce import _grids


def test_table_6_9_at_smoke_scale_sets_this_host_beside_the_thesis_pc(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "reproduce"
    result = run_main(["reproduce", "6.9", "--scale", "smoke", "--out", str(out)], capsys)
    assert result.code == 0, result.err
    written = (out / "table_6.9.md").read_text()
    assert written in result.out
    assert written.startswith("## Table 6.9 (thesis §6.3.5), smoke scale\n")
    n = CATALOGUE["6.9"].work["smoke"][0].count("updates")
    assert f"- scale: smoke ({n} timed EQLM updates after " in written
    (grid,) = _grids(written)
    table = thesis_data().table("6.9")
    assert grid[0] == ["agent", "metric", "source", *table.statistics, "check"]
    column, ours = "", dict[str, list[str]]()
    for row in grid[1:]:
        column = row[0] or column
        values = [float(c) for c in row[3:7]]
        if row[2].startswith("thesis"):
            assert values == [
                table.value(column, "update_duration_ms", s) for s in table.statistics
            ]
        else:
            assert row[2].startswith("ours: this host (")
            assert values[1] <= values[0] <= values[2]
            ours.setdefault(column, []).append(row[2])
    thesis_columns = [row[0] for row in grid[1:] if row[0]]
    assert thesis_columns == list(table.columns)
    assert list(ours) == [table.columns[0]]  # ours beside the PC only
    assert len(ours[table.columns[0]]) == 3
    assert "no Ray, MLflow or stores" in written


def test_figure_6_10_at_smoke_scale_checks_each_claim_of_the_thesis(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "reproduce"
    result = run_main(["reproduce", "6.10", "--scale", "smoke", "--out", str(out)], capsys)
    assert result.code == 0, result.err
    written = (out / "figure_6.10.md").read_text()
    assert written in result.out
    assert written.startswith("## Figure 6.10 (thesis §6.3.4), smoke scale\n")
    figure = thesis_data().figure("6.10")
    assert f"\n> {figure.statement}\n" in written
    ours, claims = _grids(written)
    work = CATALOGUE["6.10"].work["smoke"][0]
    steps = work.count("updates")
    assert ours[0][:3] == ["start", "method", f"mean at {steps}"]
    assert [row[0] for row in ours[1:]] == [s for s in STARTS for _ in range(3)]
    assert all(len(row) == len(ours[0]) for row in ours)
    assert claims[0] == ["the thesis says", *(f"ours: {s}" for s in STARTS)]
    assert [row[0] for row in claims[1:]] == list(CLAUSES)
    for row in claims[1:]:
        assert all(v.startswith(("yes: ", "no: ")) for v in row[1:]), row
    assert f"{work.count('runs')} runs x {steps} updates" in written
    assert (out / "stores" / "smoke" / "figure_6.10.png").stat().st_size > 0
    assert "stores/smoke/figure_6.10.png beside this file" in written
    # It starts from the smoke grid's pretrained networks, which it ran and stored.
    runs = CATALOGUE["6.2"].work["smoke"][1].count("pretraining runs")
    assert f"starting from pretraining run r mod {runs} of the Table 6.2 grid" in written
    (first,) = [line for line in result.out.splitlines() if line.startswith("- wall time:")]
    assert first.endswith(" s"), first
    # a rerun reads the grid back and computes the curves afresh
    again = run_main(["reproduce", "6.10", "--scale", "smoke", "--out", str(out)], capsys)
    assert again.code == 0, again.err
    (wall,) = [line for line in again.out.splitlines() if line.startswith("- wall time:")]
    assert wall.endswith("read back or continued)"), wall
