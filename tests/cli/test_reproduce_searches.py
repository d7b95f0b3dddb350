"""``lander reproduce 4.3`` and ``4.6`` at smoke scale: two TPE searches through the engine,
the chosen values beside the thesis's, the chosen agents tested beside Table 4.4 / 4.7."""

from __future__ import annotations

from pathlib import Path

import optuna
import pytest

from studies.reproduce.thesis import thesis_data
from tests.cli.helpers import run_main
from tests.cli.test_reproduce import _grids
from tests.cli.test_reproduce_training import _check_table

pytestmark = pytest.mark.usefixtures("local_ray")


@pytest.mark.parametrize(
    ("result_id", "tested_as"),
    [("4.3", "4.4"), ("4.6", "4.7")],
)
def test_a_search_table_at_smoke_scale(
    result_id: str, tested_as: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "reproduce"
    result = run_main(["reproduce", result_id, "--scale", "smoke", "--out", str(out)], capsys)
    assert result.code == 0, result.err
    written = (out / f"table_{result_id}.md").read_text()
    assert written in result.out
    hp = thesis_data().hyperparameter_table(result_id)
    heading = f"## Table {result_id} (thesis §{hp.section}), smoke scale"
    assert written.startswith(f"{heading}\n\n{hp.caption}.\n")
    assert f"The chosen agents tested, beside the thesis's Table {tested_as}:" in written
    choices = _grids(written)[0]
    labels = [f"{s.label}: {side}" for s in hp.sets.values() for side in ("thesis", "ours")]
    assert choices[0] == ["hyperparameter", *labels]
    rows = {row[0]: row[1:] for row in choices[1:]}
    for i, hs in enumerate(hp.sets.values()):
        assert rows["hidden"][2 * i] == "-".join(str(n) for n in hs.hidden)
        assert float(rows["lr"][2 * i]) == hs.lr
        assert float(rows["gamma"][2 * i]) == hs.gamma
    # the chosen trial is the study's best by Optuna's own record
    storage = f"sqlite:///{out / 'stores' / 'smoke' / 'optuna.db'}"
    for i, key in enumerate(hp.sets):
        study = optuna.load_study(study_name=f"reproduce-{result_id}-{key}-smoke", storage=storage)
        assert len(study.trials) == 2
        best = study.best_trial
        assert rows["chosen trial (study loss)"][2 * i + 1].startswith(f"{best.number} (")
        assert float(rows["lr"][2 * i + 1]) == pytest.approx(best.params["lr"], rel=1e-3)
    _check_table(tested_as, "\n".join(written.split("beside the thesis's Table")[1:]), 2)
