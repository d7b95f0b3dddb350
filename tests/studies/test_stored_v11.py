"""Stores written by an older version resume with this one to the same numbers.

tests/data/stored_v11/ holds a TPE study and an eqlm-grid, each stopped part-way by a
SIGKILLed driver, as the version of issue #11 (commit 866fcf4) stored them, and
``expected.json``: what the stores held once finished at the portable arithmetic level
(``lander.numerics``), the level this suite runs at: by the *old* code at first, and by
today's code since the kernels of ``agents/kernels.py`` changed the numbers on purpose (one
rebase; README.md there says how every file was made). Each test copies one store, resumes it
with today's ``lander sweep`` as a user types it, and reads every number back through
Optuna's and MLflow's public APIs only, so that the engine may be rewritten freely as long
as stored data stay readable and resume the same way.

MLflow keeps absolute artifact locations in its database, and ``lander`` has no command
for a store that moved; :func:`relocate` rewrites them, as a user moving the folder must.
"""

from __future__ import annotations

import contextlib
import json
import math
import shutil
import sqlite3
from pathlib import Path
from typing import Any

import optuna
import pytest
from mlflow.tracking import MlflowClient

from lander.vocabulary import stored_scheme
from tests.cli.helpers import run_main

REPO = Path(__file__).resolve().parents[2]
FIXTURE = REPO / "tests" / "data" / "stored_v11"
PLACEHOLDER = Path("/tmp/lander_v11_fixture")
"""The folder the fixture's stores were written in (their ``--root``), one per case."""

#: Trial user attributes of the old version (newer ones a resume may add are not compared).
TRIAL_ATTRS = (
    "seed_losses",
    "loss_value",
    "loss_mean",
    "loss_ci_low",
    "loss_ci_high",
    "interrupted",
    "retry_of",
    "duplicate_of",
    "fail_reason",
    "hidden",
)
#: Run tags of the old version that carry meaning (ids, hosts and times do not).
RUN_TAGS = (
    "lander.kind",
    "lander.study",
    "lander.trial",
    "lander.seed",
    "lander.state",
    "lander.interrupted",
    "lander.fail_reason",
    "lander.diverged",
    "lander.pretrain",
    "lander.init",
)


# ----------------------------------------------------------------- reading a store


def plain(value: Any) -> Any:
    """``value`` as JSON that compares equal to itself (NaN and inf as strings)."""
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    return value


def run_key(run: Any) -> str:
    """A run's place in its study or grid, from its tags (run ids are random)."""
    tags = run.data.tags
    kind = tags.get("lander.kind", "?")
    parts = {
        "trial": ("lander.trial",),
        "seed": ("lander.trial", "lander.seed"),
        "pretrain": ("lander.pretrain",),
        "init": ("lander.pretrain", "lander.init"),
        "cell": ("lander.pretrain", "lander.init", "lander.seed"),
    }.get(kind, ())
    return "/".join([kind, *(tags.get(p, "?") for p in parts)])


def read_runs(client: MlflowClient, experiment: str) -> dict[str, Any]:
    """The experiment's tags and every run: status, tags, params, metrics (last value and,
    for the per-episode curves, the whole history), parent and artifact names."""
    exp = client.get_experiment_by_name(experiment)
    assert exp is not None, f"no experiment {experiment!r}"
    runs = client.search_runs([exp.experiment_id], max_results=10_000)
    keys = {r.info.run_id: run_key(r) for r in runs}
    out: dict[str, list[Any]] = {}
    for r in runs:
        history = {
            k: [
                [m.step, m.value]
                for m in sorted(client.get_metric_history(r.info.run_id, k), key=lambda m: m.step)
            ]
            for k in sorted(r.data.metrics)
            if k.startswith("episode_")
        }
        record = {
            "status": r.info.status,
            "parent": keys.get(r.data.tags.get("mlflow.parentRunId", "")),
            "tags": {k: r.data.tags[k] for k in RUN_TAGS if k in r.data.tags},
            "params": dict(r.data.params),
            "metrics": dict(r.data.metrics),
            "history": history,
            "artifacts": sorted(a.path for a in client.list_artifacts(r.info.run_id)),
        }
        out.setdefault(keys[r.info.run_id], []).append(plain(record))
    for records in out.values():
        records.sort(key=lambda rec: json.dumps(rec, sort_keys=True))
    return {"experiment_kind": exp.tags.get("lander.kind"), "runs": out}


def read_study(root: Path, name: str) -> dict[str, Any]:
    """Every trial of the Optuna study in ``root/optuna.db`` and its MLflow runs."""
    study = optuna.load_study(study_name=name, storage=f"sqlite:///{root / 'optuna.db'}")
    trials = {
        str(t.number): plain(
            {
                "state": t.state.name,
                "params": t.params,
                "value": t.value,
                "attrs": {k: t.user_attrs[k] for k in TRIAL_ATTRS if k in t.user_attrs},
            }
        )
        for t in study.get_trials(deepcopy=False)
    }
    attrs = {k: v for k, v in study.user_attrs.items() if k in ("lander_fingerprint", "seeds")}
    client = MlflowClient(f"sqlite:///{root / 'mlflow.db'}")
    return {"study": plain(attrs), "trials": trials, **read_runs(client, name)}


def read_grid(root: Path, name: str) -> dict[str, Any]:
    """Every run of the grid's MLflow experiment in ``root/mlflow.db``."""
    return read_runs(MlflowClient(f"sqlite:///{root / 'mlflow.db'}"), name)


# ------------------------------------------------------------- moving and resuming


def relocate(store: Path, old: Path) -> None:
    """Point the MLflow store in ``store`` (written in ``old``) at its artifacts there."""
    with contextlib.closing(sqlite3.connect(store / "mlflow.db")) as db, db:
        for table, column in (("experiments", "artifact_location"), ("runs", "artifact_uri")):
            db.execute(
                f"UPDATE {table} SET {column} = replace({column}, ?, ?)",
                (old.as_uri(), store.as_uri()),
            )


def artifact_locations(store: Path) -> list[str]:
    """Every artifact location in the store (MLflow's Default experiment included)."""
    with contextlib.closing(sqlite3.connect(store / "mlflow.db")) as db:
        rows = db.execute(
            "SELECT artifact_location FROM experiments UNION ALL SELECT artifact_uri FROM runs"
        ).fetchall()
    return [r[0] for r in rows if r[0]]


def copy_store(case: str, tmp_path: Path) -> Path:
    """A relocated copy of the fixture's ``case`` store; none of it still points home."""
    store = tmp_path / case
    shutil.copytree(FIXTURE / case, store)
    relocate(store, PLACEHOLDER / case)
    locations = artifact_locations(store)
    assert not [loc for loc in locations if loc.startswith(PLACEHOLDER.as_uri())]
    assert [loc for loc in locations if loc.startswith(store.as_uri() + "/")]
    return store


def lander(capsys: pytest.CaptureFixture[str], *args: str) -> None:
    """``lander ARGS`` as a user runs it, in this process, on the module's local Ray."""
    outcome = run_main(list(args), capsys)
    assert outcome.code == 0, (
        f"lander {' '.join(args)}: exit {outcome.code}\n" + (outcome.out + outcome.err)[-4000:]
    )


def assert_still_scheme_1(store: Path, experiment: str) -> None:
    """A resumed store keeps the conventions it was written with (no tag: scheme 1)."""
    exp = MlflowClient(f"sqlite:///{store / 'mlflow.db'}").get_experiment_by_name(experiment)
    assert exp is not None and stored_scheme(exp.tags) == 1, exp


@pytest.fixture(scope="module")
def expected() -> dict[str, Any]:
    return dict(json.loads((FIXTURE / "expected.json").read_text()))


# --------------------------------------------------------------------------- tests


@pytest.mark.usefixtures("local_ray")
def test_a_stored_tpe_study_resumes_to_the_old_versions_numbers(tmp_path, expected, capsys):
    want = expected["tpe"]
    store = copy_store("tpe", tmp_path)
    # Today's Optuna and MLflow read the fixture as it was recorded (README.md: trial 0
    # complete, trial 1 left RUNNING by the killed driver).
    assert read_study(store, want["name"]) == want["partial"]

    lander(capsys, "sweep", str(FIXTURE / "tpe.toml"), "--root", str(store))

    got = read_study(store, want["name"])
    # A resume may record fingerprint keys it added since; the old ones stay as stored.
    fingerprint = got["study"].pop("lander_fingerprint")
    stored = want["final"]["study"]["lander_fingerprint"]
    assert {k: fingerprint.get(k) for k in stored} == stored
    final = want["final"]
    assert got == {**final, "study": {"seeds": final["study"]["seeds"]}}
    assert_still_scheme_1(store, want["name"])


@pytest.mark.usefixtures("local_ray")
def test_a_stored_eqlm_grid_resumes_to_the_old_versions_numbers(tmp_path, expected, capsys):
    want = expected["grid"]
    store = copy_store("grid", tmp_path)
    # As recorded: both pretraining runs and their inits, 2 of the 8 cells finished.
    assert read_grid(store, want["name"]) == want["partial"]

    lander(capsys, "sweep", str(FIXTURE / "grid.toml"), "--root", str(store))

    got = read_grid(store, want["name"])
    assert got == want["final"]
    assert_still_scheme_1(store, want["name"])
