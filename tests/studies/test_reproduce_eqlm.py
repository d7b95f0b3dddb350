"""Tables 6.2-6.8: the rules that carry an agent on, the interval over update seeds, and the
rebuilt agent is the grid's."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from lander.vocabulary import TERMINAL_METRICS, XY_POSITION
from studies.reproduce.eqlm_tables import (
    GRID_OBJECTIVES,
    REFINED_OBJECTIVES,
    choose_pair,
    choose_seed,
    episode_rows,
    front_of,
    touchdowns,
)

Z = "mean_z_velocity_mps"


def _front(rows: list[tuple[int, int, int, float]]) -> pd.DataFrame:
    return pd.DataFrame(rows, columns=["pretrain", "init", "seed", Z])


def _cells(rows: dict[int, tuple[float, float]]) -> pd.DataFrame:
    """Cells of seeds whose xy-position mean and max are given, alike in every other term."""
    out = []
    for seed, (mean, high) in rows.items():
        row = {"pretrain": 0, "init": 0, "seed": seed}
        for key in ("xy_position_m", "xy_velocity_mps", "z_velocity_mps"):
            row[f"mean_{key}"], row[f"max_{key}"] = 1.0, 2.0
        row["mean_xy_position_m"], row["max_xy_position_m"] = mean, high
        out.append(row)
    return pd.DataFrame(out)


def test_table_6_2s_front_is_of_the_means_and_6_3s_of_the_maxima() -> None:
    """§6.3.2: the grid's agents are judged by their mean terminal state, the refined seeds
    by their worst case. Seed 0 has the better mean, seed 1 the better maximum."""
    cells = _cells({0: (1.0, 50.0), 1: (3.0, 10.0)})
    assert list(front_of(cells, GRID_OBJECTIVES)["seed"]) == [0]
    assert list(front_of(cells, REFINED_OBJECTIVES)["seed"]) == [1]


def test_the_pair_with_most_front_members_is_carried_on() -> None:
    # (1, 0) has two members like (0, 0), and the lower z-velocity; (0, 1) the lowest
    # z-velocity of all but one member only.
    front = _front([(0, 0, 0, 2.0), (0, 0, 1, 3.0), (1, 0, 4, 1.5), (1, 0, 5, 9.0), (0, 1, 2, 0.1)])
    assert choose_pair(front) == (1, 0)
    # a tie on both counts goes to the lowest pair
    tie = _front([(2, 1, 0, 1.0), (2, 0, 0, 1.0)])
    assert choose_pair(tie) == (2, 0)


def test_the_member_with_the_lowest_mean_z_velocity_is_carried_on() -> None:
    front = _front([(0, 1, 8, 2.0), (0, 1, 9, 1.2), (0, 1, 10, 1.9)])
    assert choose_seed(front) == 9
    assert choose_seed(_front([(0, 1, 12, 1.0), (0, 1, 11, 1.0)])) == 11


def test_rows_of_several_update_seeds_carry_the_interval_of_their_means() -> None:
    # Four update seeds whose xy-position means are 1, 2, 3 and 4 m (two episodes each):
    # the interval of the mean over seeds lies within the seeds' means and holds 2.5.
    episodes = [(a, e, float(a + 1) + d) for a in range(4) for e, d in ((1, -0.5), (2, 0.5))]
    frame = pd.DataFrame(episodes, columns=["agent", "episode", XY_POSITION])
    for m in TERMINAL_METRICS[1:]:
        frame[m] = 1.0
    (row,) = [r for r in episode_rows(frame, "offline updated", "ours") if r.metric == XY_POSITION]
    assert row.values["mean"] == 2.5
    assert row.ci is not None
    low, high = row.ci
    assert 1.0 <= low < 2.5 < high <= 4.0
    # a frame without update seeds (open-loop flights) has no interval
    alone = episode_rows(frame.drop(columns="agent"), "open loop", "ours")
    assert all(r.ci is None for r in alone)


def test_touchdowns_count_episodes_and_grid_cells() -> None:
    landed, truncated = [True, False, False, True, False], [False, True, True, False, False]
    episodes = pd.DataFrame({"landed": landed, "truncated": truncated})
    assert touchdowns("Offline", episodes) == (
        "Offline: 2 of 5 test episodes touched down and 2 ended at the time limit still in "
        "flight, their terminal state taken there."
    )
    cells = pd.DataFrame({"episodes": [500, 500], "landed": [3, 0], "truncated": [497, 500]})
    assert touchdowns("The 2 agents", cells).startswith(
        "The 2 agents: 3 of 1000 test episodes touched down and 997 ended at the time limit"
    )


@pytest.mark.slow  # a smoke grid and two flights: about 35 s on 2 busy cores
@pytest.mark.usefixtures("local_ray")
def test_the_rebuilt_agent_flies_its_grid_cell_exactly(tmp_path: Path) -> None:
    # The grid flies its cells in batches of 4; Tables 6.4-6.8 rebuild the carried-on
    # agent alone. Flying the cell's own test episodes again must give its stored numbers.
    from studies.eqlm_grid import summarise
    from studies.kinds.eqlm_grid import GridKind
    from studies.reproduce.eqlm_flights import fly_chosen
    from studies.reproduce.eqlm_tables import grid_of
    from studies.reproduce.result import RunContext

    grid = grid_of(RunContext("smoke", tmp_path / "stores"))
    assert grid.spec.cells_per_task > 1
    grid.run(GridKind(grid.spec), "grid")
    cells = grid.cells()
    seeds, runs = grid.seeds(), grid.pretrain_runs()
    for p, i, s in [(0, 1, 1), (1, 0, 0)]:
        cell = seeds.cell(p, i, s)
        args = (grid.spec.model_dump(), grid.uri, runs[p], seeds.replay_sample(p), cell)
        frame = fly_chosen(*args, cell.test_env, grid.spec.test_episodes, False)
        flown = summarise(frame.drop(columns=["agent", "episode"]))
        row = cells[(cells.pretrain == p) & (cells.init == i) & (cells.seed == s)]
        assert len(row) == 1
        stored = row.iloc[0]
        assert {k: stored[k] for k in flown} == flown
