"""The table writer on made-up inputs: the expected markdown is written out by hand."""

from __future__ import annotations

from pathlib import Path

import pytest

from lander.numerics import cpu_id
from studies.reproduce.provenance import git_commit
from studies.reproduce.table import (
    Measured,
    Provenance,
    comparison_markdown,
    format_thesis,
    format_value,
)
from studies.reproduce.thesis import ThesisTable

PROVENANCE = Provenance(
    command="lander reproduce 9.1 --scale smoke",
    commit="abc123",
    scale="smoke",
    seeds="0-1",
    budget="2 seeds x 3 episodes",
    wall_time_s=12.345,
    machine="Some CPU, 2 cores",
)


def _table(**fields: object) -> ThesisTable:
    base: dict[str, object] = {
        "id": "9.1",
        "section": "9.2.3",
        "caption": "A made-up table of two agents",
        "statistics": ["mean", "min", "max", "std"],
        "rows": [],
    }
    return ThesisTable.model_validate({**base, **fields})


def _four(mean: float, low: float, high: float, std: float) -> dict[str, float]:
    return {"mean": mean, "min": low, "max": high, "std": std}


@pytest.mark.parametrize(
    ("value", "text"),
    [(286.0, "286"), (282.2691, "282.3"), (0.78443, "0.7844"), (7406.891, "7407"),
     (12345.6, "12346"), (2.88e-5, "2.88e-05"), (-0.309, "-0.309")],
)  # fmt: skip
def test_our_numbers_keep_four_significant_figures(value: float, text: str) -> None:
    assert format_value(value) == text


@pytest.mark.parametrize(
    ("value", "text"),
    [(286.0, "286"), (154.82, "154.82"), (7406.891, "7406.891"), (2.88e-5, "2.88e-05"),
     (0.1678, "0.1678")],
)  # fmt: skip
def test_the_thesis_numbers_print_as_transcribed(value: float, text: str) -> None:
    assert format_thesis(value) == text


def test_a_table_with_columns_text_rows_and_checks() -> None:
    table = _table(
        test_episodes=5000,
        rows=[
            ["a", "xy_position_m", "m", 2.5, 0.03, 10.8, 1.2],
            ["a", "fuel_kg", "kg", 295.5, 254.9, 408.8, 18.1],
        ],
        text=[
            {"column": "a", "metric": "landed", "statistic": "count", "value": 283, "unit": ""},
            {
                "column": "a",
                "metric": "glideslope_satisfied",
                "statistic": "rate",
                "value": 84.58,
                "unit": "%",
            },
        ],
    )
    best, pooled = "ours: best seed (1)", "ours: 2 seeds pooled"
    # Worked by hand: the best seed's 50 episodes against the thesis's 5000,
    # z = (3 - 2.5) / sqrt(1^2 / 50 + 1.2^2 / 5000) = 3.51; the rates 71.6 % of 500 and
    # 84.58 % of 5000 pool to p = 0.834, z = (0.716 - 0.8458) / sqrt(p (1 - p) (1/500 +
    # 1/5000)) = -7.44.
    ours = [
        Measured("xy_position_m", _four(3.0, 0.1, 9.0, 1.0), best, "a", episodes=50),
        Measured("xy_position_m", _four(12.0, 0.1, 99.0, 5.0), pooled, "a", (2.0, 20.0)),
        Measured("fuel_kg", _four(300.25, 250.0, 410.0, 20.0), pooled, "a", (301.0, 310.0)),
        Measured("landed", {"count": 17}, pooled, "a"),
        Measured("glideslope_satisfied", {"rate": 71.6}, best, "a", episodes=500),
    ]
    expected = """\
## Table 9.1 (thesis §9.2.3), smoke scale

A made-up table of two agents.

thesis test episodes: 5000

| agent | metric | source | mean | min | max | std | check |
|---|---|---|---|---|---|---|---|
| a | xy-position (m) | thesis | 2.5 | 0.03 | 10.8 | 1.2 |  |
|  |  | ours: best seed (1) | 3 | 0.1 | 9 | 1 | x1.2 (within x1.5); means differ (z = 3.5) |
|  |  | ours: 2 seeds pooled | 12 | 0.1 | 99 | 5 | x4.8 (outside x1.5); <IN> |
| a | fuel (kg) | thesis | 295.5 | 254.9 | 408.8 | 18.1 |  |
|  |  | ours: 2 seeds pooled | 300.2 | 250 | 410 | 20 | x1.02 (within x1.5); <OUT> |

Stated in the thesis's text:

| agent | quantity | source | value | check |
|---|---|---|---|---|
| a | test episodes that reach the ground, count | thesis | 283 |  |
|  |  | ours: 2 seeds pooled | 17 | x0.0601 (outside x1.5) |
| a | episodes keeping the glideslope (%), rate | thesis | 84.58 |  |
|  |  | ours: best seed (1) | 71.6 | x0.847 (within x1.5); rates differ (z = -7.4) |

Notes:

- a note

Provenance:

- command: `lander reproduce 9.1 --scale smoke`
- commit: abc123
- scale: smoke (2 seeds x 3 episodes)
- seeds: 0-1
- wall time: 12.3 s
- machine: Some CPU, 2 cores
"""
    expected = expected.replace("<IN>", "pooled; thesis mean inside our 95% CI")
    expected = expected.replace("<OUT>", "pooled; thesis mean outside our 95% CI")
    assert comparison_markdown(table, ours, PROVENANCE, ["a note"]) == expected


def test_a_column_only_we_have_follows_the_thesis_columns() -> None:
    table = _table(
        statistics=["mean", "max"],
        rows=[
            ["PC", "update_duration_ms", "ms", 5.06, 22.86],
            ["Jetson", "update_duration_ms", "ms", 47.5, 88.6],
        ],
        text=[
            {
                "metric": "trajectories",
                "statistic": "count",
                "value": 33,
                "unit": "",
                "where": "5.4.1",
            }
        ],
    )
    ours = [
        Measured("update_duration_ms", {"mean": 0.61, "max": 1.25, "min": 0.5}, column="this host"),
    ]
    expected = """\
## Table 9.1 (thesis §9.2.3), smoke scale

A made-up table of two agents.

| agent | metric | source | mean | max | min | check |
|---|---|---|---|---|---|---|
| PC | update duration (ms) | thesis | 5.06 | 22.86 | - |  |
| Jetson | update duration (ms) | thesis | 47.5 | 88.6 | - |  |
| this host | update duration (ms) | ours | 0.61 | 1.25 | 0.5 |  |

Stated in the thesis's text:

| agent | quantity | source | value | check |
|---|---|---|---|---|
|  | optimal trajectories solved, count | thesis (§5.4.1) | 33 |  |

Provenance:

- command: `lander reproduce 9.1 --scale smoke`
- commit: abc123
- scale: smoke (2 seeds x 3 episodes)
- seeds: 0-1
- wall time: 12.3 s
- machine: Some CPU, 2 cores
"""
    assert comparison_markdown(table, ours, PROVENANCE) == expected


def test_the_cpu_is_identified_from_cpuinfo() -> None:
    text = (
        "processor\t: 0\nvendor_id\t: GenuineIntel\ncpu family\t: 6\nmodel\t\t: 60\n"
        "model name\t: Intel(R)  Core(TM) i7-4790 CPU\nstepping\t: 3\n\n"
        "processor\t: 1\nvendor_id\t: Other\nmodel name\t: Another\n"
    )
    cpu = cpu_id(text)
    assert (cpu.vendor, cpu.family, cpu.model, cpu.stepping) == ("GenuineIntel", "6", "60", "3")
    assert str(cpu) == "Intel(R) Core(TM) i7-4790 CPU (GenuineIntel family 6 model 60 stepping 3)"
    assert cpu_id("processor\t: 0\n").family == ""


def test_outside_a_git_checkout_the_commit_is_unknown(tmp_path) -> None:
    assert git_commit(tmp_path) == "unknown"


def test_the_wall_time_is_flagged_only_for_an_ids_own_earlier_work(tmp_path) -> None:
    """The stores a scale's IDs share hold one ID's runs (or the demonstration file): an ID
    that builds on none of it did all its work itself; the ID, and one that builds on it
    (or trains on the file), did not."""
    from mlflow.tracking import MlflowClient

    from studies.reproduce.demonstrations import DEMO_FILE
    from studies.reproduce.run import held_work
    from studies.stores import default_tracking_uri

    stores = tmp_path / "stores"
    assert not held_work("4.4", stores)
    assert not stores.exists()  # looking creates no store
    stores.mkdir()
    client = MlflowClient(default_tracking_uri(stores))
    empty = client.create_experiment("reproduce-4.6-area-smoke")
    assert not held_work("4.6", stores)  # an experiment without runs holds no work
    client.create_run(empty)
    client.create_run(client.create_experiment("reproduce-6-smoke"))
    assert held_work("4.6", stores)
    assert [i for i in ("4.3", "4.4", "4.7", "5.4", "A.3") if held_work(i, stores)] == []
    # the chapter-6 tables share Table 6.2's grid, and each builds on it
    assert all(held_work(i, stores) for i in ("6.2", "6.3", "6.4", "6.5", "6.7", "6.8"))
    # the demonstration file, made by one table, is read back by another that trains on it
    others = tmp_path / "others"
    others.mkdir()
    (others / DEMO_FILE).write_bytes(b"")
    assert [i for i in ("4.4", "5.2", "5.4", "6.2", "6.4", "A.3") if held_work(i, others)] == [
        "5.4",
        "6.2",
        "6.4",
    ]


def _store_runs(stores: Path, experiment: str, tag_sets: list[dict[str, str]]) -> None:
    from mlflow.tracking import MlflowClient

    stores.mkdir(parents=True, exist_ok=True)
    client = MlflowClient(f"sqlite:///{(stores / 'mlflow.db').resolve()}")
    eid = client.create_experiment(experiment, artifact_location=(stores / "art").as_uri())
    for tags in tag_sets:
        client.create_run(eid, tags=tags)


def _tags(mode: str, simd: str, libraries: str = "numpy 2.4.6, torch 2.13.0+cpu, MKL 2024.2"):
    return {
        "lander.numerics": mode,
        "lander.simd": simd,
        "lander.libraries": libraries,
        "lander.cpu": "AMD EPYC (AuthenticAMD family 26 model 2 stepping 1)",
    }


def test_a_tables_arithmetic_is_its_stored_runs_not_the_rewriting_processes(tmp_path) -> None:
    """A table written again from its stores says what its runs computed at."""
    from studies.reproduce.provenance import arithmetic

    native = _tags("native", "numpy AVX512_ICL, torch AVX512, MKL AUTO, OpenBLAS SkylakeX")
    driver = _tags("portable", "numpy X86_V3, torch AVX2 when it loads", "MKL not loaded here")
    _store_runs(tmp_path, "reproduce-4.4-smoke", [native, native, driver])
    _store_runs(tmp_path, "reproduce-4.4-reduced", [_tags("portable", "numpy X86_V3")])
    _store_runs(tmp_path, "reproduce-4.45-smoke", [_tags("portable", "numpy X86_V3")])
    assert arithmetic(tmp_path, "reproduce-4.4-", "smoke") == (
        "native: numpy AVX512_ICL, torch AVX512, MKL AUTO, OpenBLAS SkylakeX; "
        "numpy 2.4.6, torch 2.13.0+cpu, MKL 2024.2; "
        "on AMD EPYC (AuthenticAMD family 26 model 2 stepping 1) (2 stored runs)"
    )


def test_mixed_and_unrecorded_runs_are_said_so(tmp_path) -> None:
    from studies.reproduce.provenance import arithmetic

    old: dict[str, str] = {"lander.kind": "seed"}  # a run made before the level was recorded
    _store_runs(
        tmp_path,
        "reproduce-6-reduced",
        [_tags("native", "numpy AVX512_ICL"), _tags("portable", "numpy X86_V3"), old],
    )
    said = arithmetic(tmp_path, "reproduce-6-", "reduced")
    assert said.startswith("mixed: ")
    assert "native: numpy AVX512_ICL" in said and "portable: numpy X86_V3" in said
    assert said.endswith("not recorded in 1 stored runs (made before it was recorded)")


def test_a_table_that_stores_nothing_gives_this_processs_arithmetic(tmp_path) -> None:
    from lander import numerics
    from studies.reproduce.provenance import arithmetic

    here = numerics.in_force(load_torch=True).describe()
    assert arithmetic(tmp_path / "none", "reproduce-5.2-", "full") == here
    assert not (tmp_path / "none").exists()  # no store made to find that out


def test_two_fronts_are_compared_by_size_and_their_best_and_worst_members() -> None:
    # The thesis's front: two agents; ours: three members, a pooled row left out.
    table = _table(
        statistics=["mean", "max"],
        rows=[
            ["pre 0", "xy_position_m", "m", 20.0, 100.0],
            ["pre 1", "xy_position_m", "m", 40.0, 300.0],
        ],
    )
    ours = [
        Measured("xy_position_m", {"mean": 30.0, "max": 90.0}, "ours", "ours: p0"),
        Measured("xy_position_m", {"mean": 500.0, "max": 900.0}, "ours (carried on)", "ours: p1"),
        Measured("xy_position_m", {"mean": 45.0, "max": 95.0}, "ours", "ours: p2"),
        Measured("xy_position_m", {"mean": 1.0, "max": 2.0}, "ours: 3 pooled", "ours: grid"),
    ]
    text = comparison_markdown(table, ours, PROVENANCE, front="mean")
    # best 30 / 20 = x1.5 (the band's edge, within); worst 500 / 40 = x12.5
    assert (
        "The fronts compared (each member's mean per objective):\n\n"
        "| objective | source | members | best | worst | check |\n"
        "|---|---|---|---|---|---|\n"
        "| xy-position (m), mean | thesis | 2 | 20 | 40 |  |\n"
        "| xy-position (m), mean | ours | 3 | 30 | 500 | best x1.5 (within x1.5); "
        "worst x12.5 (outside x1.5) |\n"
    ) in text.replace("|  | ours | 3", "| xy-position (m), mean | ours | 3")
    assert "fronts compared" not in comparison_markdown(table, ours, PROVENANCE)
