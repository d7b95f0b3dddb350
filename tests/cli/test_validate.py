"""``lander validate`` as typed: a tiny TPE study swept, its two best trials validated on
held-out seeds, recorded in MLflow, resumed, rerun, reported; bad input refused.

One sweep (3 trials x 2 seeds x 3 episodes, 2 test episodes) on the module's Ray serves
every test.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import numpy as np
import optuna
import pandas as pd
import pytest
from mlflow.tracking import MlflowClient

from lander.vocabulary import derive_rng
from studies.losses import seed_loss, trial_loss
from studies.pareto import counted_runs, counted_trials
from studies.stores import default_storage, default_tracking_uri
from tests.cli.helpers import run_main, tree_state

STUDY = "v-tiny"
SPEC = """\
name = "v-tiny"
kind = "tpe"
seeds = 2
episodes = 3
test_episodes = 2
loss = "area"
n_trials = 3

[agent]
preset = "reward-optimised"
overrides = { hidden = [16, 16], replay_capacity = 2000, batch_size = 16 }

[env]
scenario = "nominal"

[search_space]
lr = { type = "float", low = 1e-4, high = 3e-3, log = true }
gamma = { type = "float", low = 0.9, high = 0.99 }

[sampler]
seed = 0
n_startup_trials = 1

[bootstrap]
method = "percentile"
n_resamples = 200

[parallel]
trials_in_flight = 2
seeds_per_task = 2
threads_per_task = 1
"""
KEY = "seeds=10-11;episodes=3;test_episodes=2"


@pytest.fixture(scope="module")
def swept(tmp_path_factory: pytest.TempPathFactory, local_ray: None) -> Path:
    """The root of a swept tiny TPE study (``lander sweep SPEC --root ROOT``)."""
    root = tmp_path_factory.mktemp("validate") / "r"
    spec = root.parent / "v-tiny.toml"
    spec.write_text(SPEC)
    from cli.main import main

    assert main(["sweep", str(spec), "--root", str(root)]) == 0
    return root


def _client(root: Path) -> tuple[MlflowClient, str]:
    client = MlflowClient(default_tracking_uri(root))
    exp = client.get_experiment_by_name(STUDY)
    assert exp is not None
    return client, str(exp.experiment_id)


def _runs(client: MlflowClient, eid: str, query: str = "") -> list[Any]:
    return list(client.search_runs([eid], query, max_results=10_000))


def _table(out: str) -> list[list[str]]:
    """The rows of the printed markdown table (header and rule left out)."""
    lines = [ln for ln in out.splitlines() if ln.startswith("| ")]
    assert lines[0].startswith("| rank (tuning) | trial | tuning loss | tuning CI |"), lines
    return [[c.strip() for c in ln.strip("|").split("|")] for ln in lines[1:]]


def _ci(text: str) -> tuple[float, float]:
    low, high = re.fullmatch(r"\[(\S+), (\S+)\]", text).groups()  # type: ignore[union-attr]
    return float(low), float(high)


def _recomputed(client: MlflowClient, eid: str, parent: str, trial: int) -> Any:
    """The held-out loss from the seed runs' logged curves, as the study scores a trial."""
    seeds = _runs(client, eid, f"tags.`mlflow.parentRunId` = '{parent}'")
    losses = {}
    for run in seeds:
        history = client.get_metric_history(run.info.run_id, "episode_return")
        returns = [m.value for m in sorted(history, key=lambda m: m.step)]
        assert len(returns) == 3
        losses[int(run.data.tags["lander.seed"])] = seed_loss(np.array(returns), "area")
    assert sorted(losses) == [10, 11]
    rng = derive_rng("validation-bootstrap", trial, 10, 11)
    return trial_loss([losses[10], losses[11]], rng, method="percentile", n_resamples=200)


def test_bad_input_is_one_line_exit_2_and_writes_nothing(
    swept: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    storage = default_storage(swept)
    empty = optuna.create_study(study_name="v-empty", storage=storage)
    empty.tell(empty.ask(), state=optuna.trial.TrialState.FAIL)
    before = tree_state(swept)
    root = ["--root", str(swept)]
    cases = {
        "--seeds 1-3: overlaps the tuning seeds 0-1": [STUDY, "--top-k", "2", "--seeds", "1-3"],
        "study 'nope' is not in": ["nope", "--top-k", "2", "--seeds", "10-11"],
        "--top-k 4: study 'v-tiny' has 3 complete trials; allowed: 1-3": [
            STUDY,
            "--top-k",
            "4",
            "--seeds",
            "10-11",
        ],
        "study 'v-empty' has no complete trials": ["v-empty", "--top-k", "1", "--seeds", "10-11"],
        "argument --seeds: '10-x': expected A-B": [STUDY, "--top-k", "2", "--seeds", "10-x"],
        "argument --seeds: '11-10': the range 11-10 ends below its start; allowed: LOW-HIGH": [
            STUDY,
            "--top-k",
            "2",
            "--seeds",
            "11-10",
        ],
        "argument --top-k: 0 is not allowed": [STUDY, "--top-k", "0", "--seeds", "10-11"],
        "argument --out: t.txt: suffix '.txt' is not .md; allowed: a .md file": [
            STUDY,
            "--top-k",
            "1",
            "--seeds",
            "10-11",
            "--out",
            "t.txt",
        ],
    }
    for expected, argv in cases.items():
        got = run_main(["validate", *argv, *root], capsys)
        assert got.code == 2, (argv, got.err)
        assert len(got.error_lines) == 1, got.err
        assert expected in got.error_lines[0], got.error_lines
    unknown = run_main(["validate", "nope", "--top-k", "1", "--seeds", "10-11", *root], capsys)
    assert "studies there: v-empty, v-tiny" in unknown.err
    assert tree_state(swept) == before


def test_the_studys_settings_are_rebuilt_or_taken_from_its_checked_spec(
    swept: Path, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from studies.spec import load_spec
    from studies.validation import plan_validation

    storage, tracking = default_storage(swept), default_tracking_uri(swept)
    spec_file = swept.parent / "v-tiny.toml"
    spec = load_spec(spec_file)
    rebuilt = plan_validation(STUDY, storage, tracking, top_k=1, seeds=[10])
    assert rebuilt.spec.fingerprint() == spec.fingerprint()
    assert (rebuilt.episodes, rebuilt.test_episodes) == (3, 2)  # the study's own
    assert rebuilt.spec.parallel.seeds_per_task == 8  # not stored: the default
    given = plan_validation(
        STUDY, storage, tracking, top_k=1, seeds=[10], spec=spec, spec_source=str(spec_file)
    )
    assert given.spec.parallel.seeds_per_task == 2
    assert given.winners == rebuilt.winners
    other = tmp_path / "other.toml"
    other.write_text(SPEC.replace("episodes = 3", "episodes = 4"))
    before = tree_state(swept)
    argv = ["validate", STUDY, "--top-k", "1", "--seeds", "10-11", "--root", str(swept)]
    got = run_main([*argv, "--spec", str(other)], capsys)
    assert got.code == 2
    assert got.error_lines == [
        f"lander validate: error: --spec {other}: study 'v-tiny' was run with other "
        "settings (episodes)"
    ]
    assert tree_state(swept) == before


def test_validate_records_scores_resumes_and_reruns(
    swept: Path,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from cli import progress
    from studies.engine import Engine, SweepOptions

    # capsys is no terminal: the bar prints a line per report only with no interval
    monkeypatch.setattr(progress, "PLAIN_EVERY_S", 0.0)
    from studies.kinds.validation import ValidationKind
    from studies.validation import plan_validation

    client, eid = _client(swept)
    study = optuna.load_study(study_name=STUDY, storage=default_storage(swept))
    complete = [t for t in study.get_trials() if t.state.name == "COMPLETE"]
    best = sorted(complete, key=lambda t: (t.value, t.number))[:2]
    counted_before = sorted(r.info.run_id for r in counted_runs(client, eid))
    trials_before = sorted(r.info.run_id for r in counted_trials(client, eid))
    report = ["report", "--experiment", STUDY, "--root", str(swept)]
    assert run_main([*report, "--out", str(tmp_path / "before")], capsys).code == 0
    export = run_main(["export", STUDY, "--root", str(swept)], capsys).out

    # A driver killed after it opened the first validation's run, before its seeds ended.
    storage, tracking = default_storage(swept), default_tracking_uri(swept)
    options = SweepOptions(storage=storage, tracking_uri=tracking, root=swept)
    kind = ValidationKind(plan_validation(STUDY, storage, tracking, top_k=2, seeds=[10, 11]))
    Engine(kind, options)
    kind.recover()
    assert kind.next_units()
    (killed,) = _runs(client, eid, "tags.`lander.kind` = 'validation'")
    assert killed.info.status == "RUNNING"

    out_file = tmp_path / "validation.md"
    argv = ["validate", STUDY, "--top-k", "2", "--seeds", "10-11", "--root", str(swept)]
    got = run_main([*argv, "--out", str(out_file)], capsys)
    assert got.code == 0, got.err
    assert re.search(r"validation: 100%\|.*\| 2/2 \[", got.err), got.err[-2000:]
    # while a validation trains, the bar says how far (a first report: under 100%)
    shares = [int(s) for s in re.findall(r"training=(\d+)%", got.err)]
    assert any(0 < s < 100 for s in shares), got.err[-2000:]
    # Never counted as trials: Pareto/report runs, trial runs and the export are unchanged.
    assert sorted(r.info.run_id for r in counted_runs(client, eid)) == counted_before
    assert sorted(r.info.run_id for r in counted_trials(client, eid)) == trials_before
    assert run_main(["export", STUDY, "--root", str(swept)], capsys).out == export

    rows = _table(got.out)
    assert out_file.read_text() in got.out
    assert [int(r[1]) for r in rows] == [t.number for t in best]  # tuning-rank order
    assert [int(r[0]) for r in rows] == [1, 2]

    stale = client.get_run(killed.info.run_id)
    assert stale.info.status == "KILLED"
    assert stale.data.tags["lander.interrupted"] == "true"
    parents = {
        int(r.data.tags["lander.trial"]): r
        for r in _runs(client, eid, "tags.`lander.kind` = 'validation'")
        if r.info.status == "FINISHED"
    }
    assert sorted(parents) == sorted(t.number for t in best)
    held = []
    for row, trial in zip(rows, best, strict=True):
        assert float(row[2]) == pytest.approx(trial.value, rel=1e-5)
        assert _ci(row[3]) == pytest.approx(
            (trial.user_attrs["loss_ci_low"], trial.user_attrs["loss_ci_high"]), rel=1e-5
        )
        parent = parents[trial.number]
        tags = parent.data.tags
        assert tags["lander.validated_run"] == trial.user_attrs["mlflow_run_id"]
        assert tags["lander.validation"] == KEY
        assert tags["lander.state"] == "COMPLETE"
        expected = _recomputed(client, eid, parent.info.run_id, trial.number)
        assert parent.data.metrics["loss"] == pytest.approx(expected.value, rel=1e-12)
        assert float(row[4]) == pytest.approx(expected.value, rel=1e-5)
        assert _ci(row[5]) == pytest.approx((expected.ci_low, expected.ci_high), rel=1e-5)
        held.append(expected.value)
        for seed_run in _runs(client, eid, f"tags.`mlflow.parentRunId` = '{parent.info.run_id}'"):
            assert seed_run.data.tags["lander.kind"] == "seed"
            assert seed_run.data.tags["lander.validation"] == KEY
            folder = tmp_path / seed_run.info.run_id
            folder.mkdir()
            path = client.download_artifacts(
                seed_run.info.run_id, "test_episodes.parquet", str(folder)
            )
            assert len(pd.read_parquet(path)) == 2  # the study's own test episodes
    ranks = [int(r[6]) for r in rows]
    assert ranks == ([1, 2] if held[0] <= held[1] else [2, 1])  # ties: by tuning rank

    # A rerun trains nothing and prints the same table.
    runs_before = sorted(r.info.run_id for r in _runs(client, eid))
    again = run_main(argv, capsys)
    assert again.code == 0, again.err
    assert "nothing trained" in again.out
    assert _table(again.out) == rows
    assert sorted(r.info.run_id for r in _runs(client, eid)) == runs_before

    # The report gains a validation section and nothing else.
    assert run_main([*report, "--out", str(tmp_path / "after")], capsys).code == 0
    page = (tmp_path / "after" / "index.html").read_text()
    start = page.index('\n<section id="validation">')
    end = page.index("</section>", start) + len("</section>")
    assert page[:start] + page[end:] == (tmp_path / "before" / "index.html").read_text()
    section = page[start:end]
    for row in rows:
        assert f"<td>{row[3]}</td>" in section and f"<td>{row[5]}</td>" in section
        assert f">{row[4]}</a></td>" in section
    for trial in best:
        run_id = trial.user_attrs["mlflow_run_id"]
        assert f'/runs/{run_id}?workflowType=machine_learning">{trial.number}</a>' in section


def test_a_given_spec_whose_demonstration_file_does_not_fit_is_refused_before_work(
    tmp_path: Path,
) -> None:
    from studies.errors import StudyError
    from studies.spec import parse_spec
    from studies.validation import _check_spec

    (tmp_path / "demos.npz").write_bytes(b"the right name, not a demonstration file")
    spec = parse_spec(
        {
            "name": "v-demos",
            "kind": "tpe",
            "episodes": 3,
            "n_trials": 1,
            "demos": str(tmp_path / "demos.npz"),
            "agent": {"preset": "reward-optimised", "overrides": {"k_demo": 8}},
            "search_space": {"lr": {"type": "float", "low": 1e-4, "high": 3e-3, "log": True}},
        }
    )
    # the study's record names the same file (its name), so only the content can refuse it
    with pytest.raises(
        StudyError,
        match=r"^--spec s\.toml: spec 'v-demos': demos = .*"
        r"not a demonstration file \(not an \.npz archive",
    ):
        _check_spec(spec, "v-demos", spec.fingerprint(), "s.toml")
