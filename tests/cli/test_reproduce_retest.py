"""``lander reproduce A.3`` over a store whose test episodes lack the altitude at the end
(recorded before it was kept): the stored networks fly their tests again, the z-position
row is ours, and a stored test that the networks do not give again is refused."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from lander.vocabulary import TEST_FILE, Z_POSITION
from tests.cli.helpers import run_main

pytestmark = pytest.mark.usefixtures("local_ray")


@pytest.fixture(scope="module")
def table_a_3(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``lander reproduce A.3 --scale smoke`` once for the module: its out folder."""
    import contextlib
    import io

    from cli.main import main

    out = tmp_path_factory.mktemp("a3") / "reproduce"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["reproduce", "A.3", "--scale", "smoke", "--out", str(out)]) == 0
    return out


def _tests(out: Path) -> list[Path]:
    found = sorted((out / "stores" / "smoke").rglob(TEST_FILE))
    assert len(found) == 2  # the smoke scale's two seeds
    return found


def _z_sources(written: str) -> list[str]:
    """The source cells of the z-position rows of the table (the thesis's and ours)."""
    rows = [line.split("|")[1:-1] for line in written.splitlines() if line.startswith("| ")]
    sources, metric = [], ""
    for cells in rows[2:]:
        if cells[0].strip():
            metric = cells[0].strip()
        if metric == "z-position (m)":
            sources.append(cells[1].strip())
    return sources


def test_a_new_run_records_the_altitude_and_shows_our_row(table_a_3: Path) -> None:
    for path in _tests(table_a_3):
        assert Z_POSITION in pd.read_parquet(path).columns
    written = (table_a_3 / "table_A.3.md").read_text()
    thesis, chosen, pooled = _z_sources(written)
    assert (thesis, pooled) == ("thesis", "ours: 2 seeds pooled")
    assert chosen.startswith("ours: seed ")
    assert "tested again" not in written


def test_an_older_store_flies_its_tests_again_for_the_altitude(
    table_a_3: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = (table_a_3 / "table_A.3.md").read_text()
    for path in _tests(table_a_3):  # as a store recorded before the altitude was kept
        frame = pd.read_parquet(path)
        frame.drop(columns=[Z_POSITION]).to_parquet(path, index=False)
    argv = ["reproduce", "A.3", "--scale", "smoke", "--out", str(table_a_3)]
    result = run_main(argv, capsys)
    assert result.code == 0, result.err
    again = (table_a_3 / "table_A.3.md").read_text()
    assert "2 seeds were tested again from their stored networks" in again
    assert "every stored column came out the same" in again
    # the same rows as the run that recorded the altitude itself
    assert again.split("\nNotes:")[0] == first.split("\nNotes:")[0]
    for path in _tests(table_a_3):  # nothing is written back
        assert Z_POSITION not in pd.read_parquet(path).columns


def test_a_stored_test_the_network_does_not_give_again_is_refused(
    table_a_3: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for path in _tests(table_a_3):
        frame = pd.read_parquet(path)
        frame = frame.drop(columns=[Z_POSITION], errors="ignore")
        frame["fuel_kg"] += 1.0
        frame.to_parquet(path, index=False)
    argv = ["reproduce", "A.3", "--scale", "smoke", "--out", str(table_a_3)]
    result = run_main(argv, capsys)
    assert result.code == 2
    assert result.error_lines[-1:] == [
        "lander reproduce: error: study 'reproduce-A.3-smoke', seed 0: flown again from its stored "
        "network, its test differs from the stored one in ['fuel_kg'] (another machine, or "
        "another version of the code?); train it anew: the same command with a new --out "
        "folder"
    ]
