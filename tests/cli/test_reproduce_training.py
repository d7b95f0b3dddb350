"""``lander reproduce`` of the trained tables (4.4, 4.5, 4.7, 5.4, A.3) at smoke scale:
the command as typed, through the engine and MLflow; the table's shape and the thesis's
column from the data; a rerun that trains nothing and gives the same numbers."""

from __future__ import annotations

from pathlib import Path

import pytest
from mlflow.tracking import MlflowClient

from studies.reproduce.thesis import METRICS, thesis_data
from tests.cli.helpers import run_main
from tests.cli.test_reproduce import _grids

pytestmark = pytest.mark.usefixtures("local_ray")


def _label(key: str) -> str:
    text, unit = METRICS[key]
    return f"{text} ({unit})" if unit else text


def _check_table(result_id: str, written: str, seeds: int) -> None:
    """Every thesis row as the data holds it, and after it our chosen seed and the pool
    (the seed alone when the column has one)."""
    table = thesis_data().table(result_id)
    grid = _grids(written)[0]
    with_column = any(r.column for r in table.rows)
    head = ["agent"] if with_column else []
    assert grid[0] == [*head, "metric", "source", *table.statistics, "check"]
    lead = len(head) + 1
    column, metric = "", ""
    ours: dict[tuple[str, str], list[str]] = {}
    thesis_seen = set()
    for row in grid[1:]:
        if with_column and row[0]:
            column = row[0]
        if row[lead - 1]:
            metric = row[lead - 1]
        source, values = row[lead], row[lead + 1 : lead + 1 + len(table.statistics)]
        if source.startswith("thesis"):
            key = next(k for k in table.metrics if _label(k) == metric)
            expected = [table.value(column, key, s) for s in table.statistics]
            assert [float(v) for v in values] == expected, (column, metric)
            thesis_seen.add((column, key))
        else:
            assert all(v != "-" for v in values), row
            ours.setdefault((column, metric), []).append(source)
    assert thesis_seen == {(r.column, r.metric) for r in table.rows}
    for (column, metric), sources in ours.items():
        # a column of one seed shows it once: the pool would repeat it
        assert len(sources) == (2 if seeds > 1 else 1), (column, metric, sources)
        assert sources[0].startswith("ours: seed ")
        assert sources[1:] == ([f"ours: {seeds} seeds pooled"] if seeds > 1 else [])
    assert {c for c, _ in ours} == {r.column for r in table.rows}


@pytest.fixture(scope="module")
def table_4_4(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """README's ``lander reproduce 4.4 --scale smoke``, as typed, in a new folder, once for
    the module (the README's test leaves this line to this fixture): (its out, stdout)."""
    import contextlib
    import io

    from cli.main import main

    workspace = tmp_path_factory.mktemp("t44")
    buffer = io.StringIO()
    with contextlib.chdir(workspace), contextlib.redirect_stdout(buffer):
        code = main(["reproduce", "4.4", "--scale", "smoke"])
    assert code == 0
    return workspace / "runs" / "reproduce", buffer.getvalue()


@pytest.mark.parametrize(
    ("result_id", "seeds"), [("4.4", 2), ("4.7", 2), ("5.4", 2), ("A.3", 2), ("4.5", 1)]
)
def test_smoke_scale_writes_the_table_beside_the_thesis(
    result_id: str,
    seeds: int,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    table_4_4: tuple[Path, str],
) -> None:
    if result_id == "4.4":
        out, stdout = table_4_4
    else:
        out = tmp_path / "reproduce"
        result = run_main(["reproduce", result_id, "--scale", "smoke", "--out", str(out)], capsys)
        assert result.code == 0, result.err
        stdout = result.out
    written = (out / f"table_{result_id}.md").read_text()
    assert written in stdout
    assert written.split("\n", 1)[0].endswith("), smoke scale")
    assert written.startswith(f"## Table {result_id} (thesis §")
    _check_table(result_id, written, seeds)
    assert f"- seeds: {'0' if seeds == 1 else f'0-{seeds - 1}'}" in written
    # recorded in MLflow: a trial run per column, a seed run per seed
    client = MlflowClient(f"sqlite:///{out / 'stores' / 'smoke' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name(f"reproduce-{result_id}-smoke")
    assert experiment is not None
    runs = client.search_runs([experiment.experiment_id])
    columns = len({r.column for r in thesis_data().table(result_id).rows})
    kinds = sorted(r.data.tags["lander.kind"] for r in runs)
    assert kinds == ["seed"] * (columns * seeds) + ["trial"] * columns


def test_a_rerun_trains_nothing_and_gives_the_same_numbers(
    capsys: pytest.CaptureFixture[str], table_4_4: tuple[Path, str]
) -> None:
    out, _ = table_4_4
    argv = ["reproduce", "4.4", "--scale", "smoke", "--out", str(out)]
    first = (out / "table_4.4.md").read_text()
    db = out / "stores" / "smoke" / "mlflow.db"
    client = MlflowClient(f"sqlite:///{db}")
    experiment = client.get_experiment_by_name("reproduce-4.4-smoke")
    assert experiment is not None
    eid = experiment.experiment_id
    before = sorted(r.info.run_id for r in client.search_runs([eid]))
    assert run_main(argv, capsys).code == 0
    again = (out / "table_4.4.md").read_text()
    assert sorted(r.info.run_id for r in client.search_runs([eid])) == before

    def numbers(text: str) -> str:
        return text.split("\nProvenance:")[0]

    assert numbers(again) == numbers(first)
    # the first run did the work, the rerun went on from its stores: its time is not the work's
    (first_time,) = [line for line in first.splitlines() if line.startswith("- wall time:")]
    (again_time,) = [line for line in again.splitlines() if line.startswith("- wall time:")]
    assert "continued" not in first_time
    assert again_time.endswith(
        " s (this command's; its stores held earlier commands' work, read back or continued)"
    )


def test_the_chosen_seed_follows_the_thesis_rule_not_the_test(
    table_4_4: tuple[Path, str],
) -> None:
    """The seed a table shows is the one its learning curve's loss picks (from MLflow)."""
    from studies.losses import seed_loss

    out, _ = table_4_4
    written = (out / "table_4.4.md").read_text()
    client = MlflowClient(f"sqlite:///{out / 'stores' / 'smoke' / 'mlflow.db'}")
    experiment = client.get_experiment_by_name("reproduce-4.4-smoke")
    assert experiment is not None
    eid = experiment.experiment_id
    rules = {"area-optimised": "area", "reward-optimised": "reward"}
    for column, loss in rules.items():
        curves = {}
        for run in client.search_runs(
            [eid], f"tags.`lander.kind` = 'seed' and params.`param.preset` = '{column}'"
        ):
            history = client.get_metric_history(run.info.run_id, "episode_return")
            curves[int(run.data.tags["lander.seed"])] = [m.value for m in history]
        losses = {s: seed_loss(c, loss) for s, c in curves.items()}
        chosen = min(sorted(losses), key=losses.__getitem__)
        assert f"- {column}: seed {chosen} is " in written
