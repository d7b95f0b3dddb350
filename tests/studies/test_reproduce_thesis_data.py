"""The transcription of the thesis's numbers: its schema, and its internal consistency.

The tests cannot read the thesis, so they check what the thesis itself implies: min <=
mean <= max and a std no wider than half the range for every row, Pareto fronts that are
fronts, the claims its prose makes about its own tables, and the hyperparameter tables
against the presets transcribed separately in agents/config.py.
"""

from __future__ import annotations

import itertools

import pytest

from agents.config import PRESET_ENVIRONMENTS, PRESETS
from studies.reproduce.thesis import ThesisDataError, ThesisTable, parse_thesis_data, thesis_data

TABLES = ("4.4", "4.5", "4.7", "5.2", "5.4", "6.2", "6.3", "6.4", "6.5", "6.7", "6.8", "6.9", "A.3")


def _groups(table: ThesisTable) -> dict[tuple[str, str], dict[str, float]]:
    groups: dict[tuple[str, str], dict[str, float]] = {}
    for r in table.rows:
        groups.setdefault((r.column, r.metric), {})[r.statistic] = r.value
    return groups


def test_every_table_figure_and_search_is_held_with_every_statistic() -> None:
    data = thesis_data()
    assert [t.id for t in data.tables] == list(TABLES)
    assert [h.id for h in data.hyperparameters] == ["4.3", "4.6"]
    assert [f.id for f in data.figures] == ["6.10"]
    for table in data.tables:
        for key, stats in _groups(table).items():
            assert list(stats) == list(table.statistics), (table.id, key)


@pytest.mark.parametrize("table_id", TABLES)
def test_min_mean_max_and_std_of_every_row_are_consistent(table_id: str) -> None:
    for key, s in _groups(thesis_data().table(table_id)).items():
        if "min" in s:
            assert s["min"] <= s["mean"], key
        assert s["mean"] <= s["max"], key
        if "std" in s:
            # a sample std exceeds half the range by at most sqrt(n / (n - 1)), <= 2 % here
            assert 0 <= s["std"] <= 1.02 * (s["max"] - s["min"]) / 2, key


@pytest.mark.parametrize("table_id", ["6.2", "6.3"])
def test_the_chapter_6_fronts_are_pareto_fronts(table_id: str) -> None:
    table = thesis_data().table(table_id)
    points = {
        c: [table.value(c, m, s) for m in table.metrics for s in ("mean", "max")]
        for c in table.columns
    }
    for a, b in itertools.permutations(points, 2):
        dominated = all(x <= y for x, y in zip(points[a], points[b], strict=True))
        assert not dominated, f"{a} dominates {b} in Table {table_id}"


def test_the_prose_claims_about_the_tables_hold() -> None:
    data = thesis_data()
    t63 = data.table("6.3")
    z = {c: t63.value(c, "z_velocity_mps", "mean") for c in t63.columns}
    # §6.3.2: seed 25's mean z-velocity is 34% below seed 1's and 41% below seed 3's
    assert round(1 - z["seed 25"] / z["seed 1"], 2) == 0.34
    assert round(1 - z["seed 25"] / z["seed 3"], 2) == 0.41
    t67 = data.table("6.7")
    # §6.3.4: online better on average everywhere; worse in the worst case except z-velocity
    for metric in t67.metrics:
        on, off = (t67.value(c, metric, "mean") for c in ("online updated", "offline updated"))
        assert on < off, metric
        on, off = (t67.value(c, metric, "max") for c in ("online updated", "offline updated"))
        assert (on < off) == (metric == "z_velocity_mps"), metric
    t64 = data.table("6.4")
    # §6.3.3: the pretrained agent is better in position and fuel, worse in velocity
    for metric, pretrained_better in (
        ("xy_position_m", True),
        ("fuel_kg", True),
        ("xy_velocity_mps", False),
        ("z_velocity_mps", False),
    ):
        pre, eq = (t64.value(c, metric, "mean") for c in ("pretrained", "EQLM updates"))
        assert (pre < eq) == pretrained_better, metric
    t54 = data.table("5.4")
    # §5.4.4: with demonstrations, a larger mean position, lower velocities, more fuel
    for metric, larger_with_demos in (
        ("xy_position_m", True),
        ("xy_velocity_mps", False),
        ("z_velocity_mps", False),
        ("fuel_kg", True),
    ):
        k0, k26 = (t54.value(c, metric, "mean") for c in ("k_demo = 0", "k_demo = 26"))
        assert (k26 > k0) == larger_with_demos, metric
    # §4.3.3: PPO lands within 1.2 m at most, against 7.918 m and 10.798 m for DQN
    t44, t45 = data.table("4.4"), data.table("4.5")
    assert t45.value("PPO", "xy_position_m", "max") == 1.2
    assert t44.value("reward-optimised", "xy_position_m", "max") == 7.918
    assert t44.value("area-optimised", "xy_position_m", "max") == 10.798


def test_the_hyperparameter_tables_match_the_presets() -> None:
    for table in thesis_data().hyperparameters:
        for preset, chosen in table.sets.items():
            config = PRESETS[preset]
            fields = chosen.model_dump(exclude={"label", "tmax_xy_n"})
            assert {k: getattr(config, k) for k in fields} == fields, preset
            _, overrides = PRESET_ENVIRONMENTS[preset]
            assert overrides["observation"] == table.state, preset
            assert overrides["tmax_xy_n"] == chosen.tmax_xy_n, preset


def test_the_test_episode_counts_follow_the_thesis_protocol() -> None:
    data = thesis_data()
    for table_id in ("4.4", "4.5", "4.7", "5.4", "6.4", "6.7", "A.3"):
        assert data.table(table_id).test_episodes == 5000, table_id
    for table_id in ("6.2", "6.3"):
        assert data.table(table_id).test_episodes == 500, table_id
    for table_id in ("6.5", "6.8"):
        counts = data.table(table_id).test_episodes
        assert counts == {"EQLM updates + 10 m descent": 5000, "full optimal trajectories": 3300}
    for table_id in ("5.2", "6.9"):
        assert data.table(table_id).test_episodes is None


HEAD = 'thesis_machine = "x"\n'
TABLE = """
[[table]]
id = "9.1"
section = "9.2"
caption = "A made-up table for the schema tests"
statistics = ["mean", "max"]
"""


@pytest.mark.parametrize(
    ("body", "says"),
    [
        ('rows = [["a", "fuel_kg", "m", 1.0, 2.0]]', "unit 'm' of metric 'fuel_kg'; allowed: 'kg'"),
        ('rows = [["a", "fuel", "kg", 1.0, 2.0]]', "metric 'fuel' is unknown; allowed:"),
        ('rows = [["a", "fuel_kg", "kg", 1.0]]', "expected [column, metric, unit] and 2 values"),
        (
            'rows = [["a", "fuel_kg", "kg", 1.0, 2.0]]\ntest_episodes = { b = 5 }',
            "test_episodes names ['b']; allowed: its columns ['a']",
        ),
        (
            'rows = [["a", "fuel_kg", "kg", 1.0, 2.0], ["a", "fuel_kg", "kg", 1.0, 2.0]]',
            "given twice",
        ),
        ('rows = []\nstatistics = ["mean", "median"]', "statistics"),
    ],
)
def test_a_file_off_the_schema_is_refused_in_one_line(body: str, says: str) -> None:
    text = HEAD + TABLE + body + "\n"
    if "median" in body:  # a second `statistics` key replaces the table's
        text = HEAD + TABLE.replace('statistics = ["mean", "max"]\n', "") + body + "\n"
    with pytest.raises(ThesisDataError) as error:
        parse_thesis_data(text, "made-up.toml")
    message = str(error.value)
    assert message.startswith("made-up.toml: table.0")
    assert says in message
    assert "\n" not in message


def test_a_well_formed_table_expands_to_one_row_per_number() -> None:
    data = parse_thesis_data(HEAD + TABLE + 'rows = [["a", "fuel_kg", "kg", 1.5, 2.5]]\n')
    table = data.table("9.1")
    assert [(r.column, r.metric, r.statistic, r.value, r.unit) for r in table.rows] == [
        ("a", "fuel_kg", "mean", 1.5, "kg"),
        ("a", "fuel_kg", "max", 2.5, "kg"),
    ]
