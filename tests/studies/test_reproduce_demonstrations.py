"""Table 5.2's runner: one row of ours for every number of the thesis, deterministically."""

from __future__ import annotations

from pathlib import Path

import pytest

from studies.kind import Progress
from studies.reproduce.demonstrations import SMOKE_INITIAL_CONDITIONS, run_table_5_2
from studies.reproduce.result import Reproduction, RunContext
from studies.reproduce.thesis import thesis_data


@pytest.fixture(scope="module")
def smoke(tmp_path_factory: pytest.TempPathFactory) -> Reproduction:
    return run_table_5_2(RunContext("smoke", tmp_path_factory.mktemp("stores")))


def test_every_number_of_table_5_2_gets_a_row_of_ours(smoke: Reproduction) -> None:
    table = thesis_data().table("5.2")
    thesis = {(r.metric, r.statistic) for r in (*table.rows, *table.text)}
    ours = {(m.metric, s) for m in smoke.measured for s in m.values}
    assert thesis <= ours
    solved = next(m for m in smoke.measured if m.metric == "trajectories")
    assert solved.values == {"count": len(SMOKE_INITIAL_CONDITIONS)}
    for m in smoke.measured:
        if "min" in m.values:
            assert m.values["min"] <= m.values["mean"] <= m.values["max"], m.label


def test_the_same_scale_gives_the_same_numbers(smoke: Reproduction, tmp_path: Path) -> None:
    done: list[tuple[int, int]] = []

    def progress(p: Progress) -> None:
        done.append((p.done, p.total))

    again = run_table_5_2(RunContext("smoke", tmp_path, progress=progress))
    assert again == smoke
    total = len(SMOKE_INITIAL_CONDITIONS)
    assert done == [(i, total) for i in range(1, total + 1)]
