"""Table 6.9's timing and Figure 6.10's weight-change check: counts, verdicts on made-up
curves, the figure's markdown, determinism. No timing is asserted."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from studies.kind import Progress
from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.eqlm_timing import (
    CLAUSES,
    EQLM,
    STARTS,
    Curve,
    check_claims,
    checkpoints,
    duration_stats,
    figure_comparison,
    rmsprop_method,
    run_table_6_9,
    time_calls,
    weight_change_curves,
    weight_change_run,
)
from studies.reproduce.result import RunContext
from studies.reproduce.table import Claim, FigureComparison, Provenance, figure_markdown
from studies.reproduce.thesis import ThesisFigure, thesis_data

STEPS = 100
LOW, HIGH = rmsprop_method(1e-5), rmsprop_method(1e-4)


def _line(final: float, steps: int = STEPS) -> np.ndarray:
    """Two runs whose distance from beta_0 grows evenly to ``final``."""
    return np.tile(np.linspace(final / steps, final, steps), (2, 1))


def _jagged(final: float, steps: int = STEPS, swing: float = 0.8) -> np.ndarray:
    """Two runs that reach ``final`` in alternating long and short steps (1 +- swing)."""
    change = np.where(np.arange(steps) % 2 == 0, 1 + swing, 1 - swing) * final / steps
    return np.tile(np.cumsum(change), (2, 1))


def _curve(distance: np.ndarray) -> Curve:
    step = np.abs(np.diff(distance, axis=1, prepend=0.0))
    return Curve(distance, step)


def _curves(eqlm: np.ndarray, low: np.ndarray, high: np.ndarray) -> dict[str, Curve]:
    return {EQLM: _curve(eqlm), LOW: _curve(low), HIGH: _curve(high)}


# ------------------------------------------------------------------------- Table 6.9


def test_time_calls_times_n_calls_after_the_warmup() -> None:
    calls: list[int] = []
    told: list[int] = []
    times = time_calls(lambda: calls.append(1), 7, 3, told.append)
    assert len(calls) == 10
    assert len(times) == 7
    assert told == [1, 2, 3, 4, 5, 6, 7]
    assert all(t >= 0 for t in times)


def test_duration_stats_are_the_population_statistics() -> None:
    stats = duration_stats([1.0, 2.0, 3.0, 6.0])
    assert stats == {"mean": 3.0, "min": 1.0, "max": 6.0, "std": math.sqrt(3.5)}


def test_table_6_9_times_as_many_updates_as_the_scale_says(tmp_path: Path) -> None:
    events: list[Progress] = []
    result = run_table_6_9(RunContext("smoke", tmp_path, progress=events.append))
    n = CATALOGUE["6.9"].work["smoke"][0].count("updates")
    assert n > 1
    phases = {e.phase: e.total for e in events}
    assert len(phases) == len(result.measured) == 3
    assert set(phases.values()) == {n}
    for phase in phases:
        assert [e.done for e in events if e.phase == phase] == list(range(1, n + 1))
    for m in result.measured:
        assert m.metric == "update_duration_ms"
        assert m.column == thesis_data().table("6.9").columns[0]
        assert m.label.startswith("ours: this host (")
        assert set(m.values) == {"mean", "min", "max", "std"}
        assert m.values["min"] <= m.values["mean"] <= m.values["max"]
    assert f"{n} timed EQLM updates" in result.budget
    assert list(tmp_path.iterdir()) == []  # a timing needs no stores


# ------------------------------------------------------------------------ Figure 6.10


def test_the_thesis_s_shape_makes_every_claim_hold() -> None:
    verdicts = check_claims(_curves(_jagged(5.0), _line(0.04), _line(0.4)))
    assert [v.split(":")[0] for v in verdicts] == ["yes", "yes", "yes", "yes"]
    assert "x125" in verdicts[0] and "x12.5" in verdicts[0]
    assert "x10" in verdicts[1]


def test_eqlm_moving_less_than_rmsprop_fails_the_first_and_third_claims() -> None:
    verdicts = check_claims(_curves(_jagged(0.08), _line(0.04), _line(0.4)))
    assert [v.split(":")[0] for v in verdicts] == ["no", "yes", "no", "yes"]


def test_eqlm_only_twice_as_far_is_not_much_further() -> None:
    verdicts = check_claims(_curves(_jagged(0.8), _line(0.04), _line(0.4)))
    assert verdicts[0].startswith("no: ") and verdicts[2].startswith("no: ")


@pytest.mark.parametrize(("high", "holds"), [(0.1, "no"), (0.13, "yes"), (1.2, "yes"), (1.3, "no")])
def test_about_tenfold_allows_half_a_decade_either_side(high: float, holds: str) -> None:
    verdicts = check_claims(_curves(_jagged(50.0), _line(0.04), _line(high)))
    assert verdicts[1].split(":")[0] == holds


def test_a_smooth_eqlm_does_not_fluctuate_more_however_far_it_moves() -> None:
    verdicts = check_claims(_curves(_line(5.0), _line(0.04), _jagged(0.4)))
    assert verdicts[3].startswith("no: ")
    assert verdicts[0].startswith("yes: ")


@pytest.mark.parametrize(
    ("low_swing", "high_swing", "holds"),
    # EQLM swings 0.4: more means at least a quarter more than each (0.35 is a near tie)
    [(0.2, 0.6, "no"), (0.6, 0.2, "no"), (0.2, 0.3, "yes"), (0.2, 0.35, "no"), (0.35, 0.2, "no")],
)
def test_eqlm_must_fluctuate_more_than_both_rates(
    low_swing: float, high_swing: float, holds: str
) -> None:
    curves = _curves(
        _jagged(5.0, swing=0.4), _jagged(0.04, swing=low_swing), _jagged(0.4, swing=high_swing)
    )
    assert check_claims(curves)[3].split(":")[0] == holds


def test_fluctuation_is_zero_on_a_straight_line_and_scale_free() -> None:
    assert _curve(_line(3.0)).fluctuation == pytest.approx(0.0, abs=1e-12)
    assert _curve(_jagged(5.0)).fluctuation == pytest.approx(_curve(_jagged(0.05)).fluctuation)
    # alternating 1.8, 0.2: mean |change| 1, std 0.8 (in units of final / steps)
    assert _curve(_jagged(1.0)).fluctuation == pytest.approx(0.8)


def test_back_share_counts_the_updates_that_move_back() -> None:
    distance = np.array([[1.0, 2.0, 1.5, 3.0, 2.0], [1.0, 2.0, 3.0, 4.0, 5.0]])
    assert _curve(distance).back_share == pytest.approx(2 / 8)


@pytest.mark.parametrize(("steps", "shown"), [(100, [10, 50, 100]), (10, [10]), (7, [7])])
def test_the_grid_shows_updates_10_50_100_and_the_last(steps: int, shown: list[int]) -> None:
    assert checkpoints(steps) == shown


def test_every_checked_clause_is_the_thesis_s_words() -> None:
    statement = thesis_data().figure("6.10").statement
    assert all(clause in statement for clause in CLAUSES)
    assert len(CLAUSES) == 4


def _figure_curves() -> dict[tuple[str, str], Curve]:
    curves = _curves(_jagged(5.0, 10), _line(0.04, 10), _line(0.4, 10))
    return {(start, m): c for start in STARTS for m, c in curves.items()}


def test_the_figure_grid_has_a_row_per_start_and_method_and_a_claim_per_clause() -> None:
    ours = figure_comparison(_figure_curves(), thesis_data().figure("6.10").statement)
    assert ours.setups == tuple(STARTS)
    assert [r[:2] for r in ours.rows] == [(s, m) for s in STARTS for m in (EQLM, LOW, HIGH)]
    assert ours.head[2:4] == ("mean at 10", "std over runs at 10")
    assert [c.clause for c in ours.claims] == list(CLAUSES)
    assert ours.rows[0][2] == "5"  # EQLM's mean distance after update 10


def test_a_statement_that_changed_is_refused() -> None:
    with pytest.raises(ValueError, match="no longer says"):
        figure_comparison(_figure_curves(), "EQLM moves the weights further than RMSprop does.")


def test_figure_markdown_on_made_up_inputs() -> None:
    figure = ThesisFigure(
        id="9.9",
        section="9.1.2",
        caption="A made-up figure of two methods",
        statement="Method A moves further than method B; and A fluctuates more than B does.",
    )
    ours = FigureComparison(
        ("method", "mean at 10"),
        (("A", "5"), ("B", "0.4")),
        ("start 1", "start 2"),
        (Claim("A moves further", ("yes: 5 vs 0.4", "no: 0.1 vs 0.4")),),
    )
    provenance = Provenance("lander reproduce 9.9", "abc", "smoke", "0-1", "2 runs", 1.25, "CPU")
    expected = """\
## Figure 9.9 (thesis §9.1.2), smoke scale

A made-up figure of two methods.

The thesis gives no numbers; it states:

> Method A moves further than method B; and A fluctuates more than B does.

Ours:

| method | mean at 10 |
|---|---|
| A | 5 |
| B | 0.4 |

Claim by claim:

| the thesis says | ours: start 1 | ours: start 2 |
|---|---|---|
| A moves further | yes: 5 vs 0.4 | no: 0.1 vs 0.4 |

Notes:

- a note

Provenance:

- command: `lander reproduce 9.9`
- commit: abc
- scale: smoke (2 runs)
- seeds: 0-1
- wall time: 1.2 s
- machine: CPU
"""
    assert figure_markdown(figure, ours, provenance, ["a note"]) == expected


def test_a_figure_grid_refuses_rows_and_claims_of_the_wrong_width() -> None:
    with pytest.raises(ValueError, match="every row needs 2 cells"):
        FigureComparison(("a", "b"), (("1",),), ("s",), ())
    with pytest.raises(ValueError, match="one verdict per setup"):
        FigureComparison(("a",), (), ("s", "t"), (Claim("c", ("yes",)),))


def test_a_run_is_the_same_every_time_and_alone_or_beside_others() -> None:
    first = weight_change_run(1, 3)
    again = weight_change_run(1, 3)
    assert first.keys() == again.keys()
    assert len(first) == len(STARTS) * 3
    for key, (distance, step) in first.items():
        np.testing.assert_array_equal(distance, again[key][0])
        np.testing.assert_array_equal(step, again[key][1])
        assert distance.shape == step.shape == (3,)
    pair = weight_change_curves(2, 3)
    for key, (distance, _) in first.items():
        np.testing.assert_array_equal(pair[key].distance[1], distance)
        assert not np.array_equal(pair[key].distance[0], distance)  # runs differ
