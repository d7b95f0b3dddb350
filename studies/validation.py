"""Held-out validation of a study's winners: what to train, how to score it, its table.

A study's best trial is chosen by its tuning loss, so that loss is optimistic by selection
(Eimer et al., ICML 2023, recommend separate tuning and test seeds; issue #16). ``lander
validate`` trains the K best COMPLETE trials (lowest study loss first, ties by trial
number) again on fresh seeds and scores them with the study's own loss: each seed's loss
on its learning curve, then the upper end of the bootstrap CI of their mean
(:func:`studies.losses.trial_loss`, with the study's bootstrap settings).

:func:`plan_validation` reads the stores (never writes) and refuses bad input in one line:
an unknown study (naming those there are), held-out seeds that overlap the tuning seeds, a
study without complete trials, a K larger than its complete trials. A trial's
configuration comes from what the study stored: its parameters, and the spec's settings
recorded as the study's fingerprint (agent, environment, search space, seeds, episodes,
loss, bootstrap, and since then the test episodes). The fingerprint lacks the spec's
``[parallel]`` and the demonstration file's folder (and, in a study stored before,
``test_episodes``): a missing test-episode count is read from its seed runs, ``[parallel]``
takes its defaults, and a study that trained with demonstrations
needs its spec (``--spec``), which is then checked against the fingerprint. The rebuilt
agent configuration is checked against the one the trial's MLflow run logged.

The table (:class:`ValidationTable`) is stored as a summary run's artifacts; the report
reads it back with :func:`read_validations`. Everything here only reads the stores.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from lander.vocabulary import (
    LOSS,
    RUN_SEED,
    RUN_VALIDATION,
    RUN_VALIDATION_SUMMARY,
    SUCCESS_RATE,
    TAG_FAIL_REASON,
    TAG_KIND,
    TAG_PARENT,
    TAG_STATE,
    TAG_STUDY,
    TAG_TRIAL,
    TAG_VALIDATION,
    TEST_FILE,
    TEST_PREFIX,
    VALIDATION_ROWS_FILE,
    derive_rng,
)
from studies.errors import StudyError
from studies.kinds.trial_runs import PARAM_LIMIT
from studies.stores import mask_url, open_tracking, quiet_artifact_downloads

if TYPE_CHECKING:
    import numpy as np

    from studies.losses import TrialLoss
    from studies.spec import StudySpec

_REBUILT = (
    "kind",
    "seeds",
    "episodes",
    "loss",
    "loss_last_n",
    "agent",
    "env",
    "test_env",
    "test_episodes",
    "search_space",
    "search_space_fn",
    "grid",
    "bootstrap",
    "batch_total",
)
"""The fingerprint's keys a spec is rebuilt from (the others do not change a trial)."""


def seeds_text(seeds: Sequence[int]) -> str:
    """``10-13`` for a run of consecutive seeds, else ``1, 4, 7``."""
    s = sorted(seeds)
    if len(s) > 1 and s == list(range(s[0], s[-1] + 1)):
        return f"{s[0]}-{s[-1]}"
    return ", ".join(str(x) for x in s)


def validation_key(seeds: Sequence[int], episodes: int, test_episodes: int) -> str:
    """What makes two validations of a trial the same work (the ``lander.validation`` tag)."""
    seeds_part = seeds_text(seeds).replace(" ", "")
    return f"seeds={seeds_part};episodes={episodes};test_episodes={test_episodes}"


def heldout_random_state(trial: int, seeds: Sequence[int]) -> np.random.Generator:
    """The bootstrap generator of trial ``trial``'s validation on ``seeds``."""
    return derive_rng("validation-bootstrap", trial, *seeds)


def heldout_loss(spec: StudySpec, trial: int, seed_losses: dict[int, float]) -> TrialLoss:
    """The study's loss of a validation: its bootstrap over the held-out seeds' losses."""
    from studies.losses import trial_loss

    seeds = sorted(seed_losses)
    b = spec.bootstrap
    return trial_loss(
        [seed_losses[s] for s in seeds],
        heldout_random_state(trial, seeds),
        method=b.method,
        n_resamples=b.n_resamples,
        confidence=b.confidence,
    )


# ------------------------------------------------------------------ the plan


@dataclass(frozen=True)
class Winner:
    """One of the K best trials, and the configuration it is trained again with."""

    rank: int
    """Its rank by the study loss (1: the study's best)."""
    number: int
    loss: float
    mean: float
    ci_low: float
    ci_high: float
    params: dict[str, Any]
    """The agent-level parameters (as the trial's run logged them under ``param.``)."""
    agent: dict[str, Any]
    env: dict[str, Any]
    run_id: str
    """The trial's MLflow parent run."""


@dataclass(frozen=True)
class ValidationPlan:
    """Everything a validation needs, read and checked before anything is written."""

    study: str
    storage: str
    tracking_uri: str
    experiment_id: str
    spec: StudySpec
    tuning_seeds: tuple[int, ...]
    seeds: tuple[int, ...]
    episodes: int
    test_episodes: int
    winners: tuple[Winner, ...]

    @property
    def key(self) -> str:
        return validation_key(self.seeds, self.episodes, self.test_episodes)

    @property
    def top_k(self) -> int:
        return len(self.winners)


def ranked_complete(trials: Sequence[Any]) -> list[Any]:
    """The COMPLETE trials, best first: by the study loss, ties by trial number."""
    done = [t for t in trials if t.state.name == "COMPLETE" and t.value is not None]
    return sorted(done, key=lambda t: (float(t.value), t.number))


def rebuild_spec(name: str, fingerprint: dict[str, Any], n_trials: int) -> StudySpec:
    """The study's spec as far as a trial's meaning goes, from its stored fingerprint."""
    from studies.spec import parse_spec

    missing = [k for k in ("kind", "seeds", "episodes", "agent", "env") if k not in fingerprint]
    if missing:
        raise StudyError(
            f"study {name!r} did not store its settings ({', '.join(missing)}); "
            "give its spec with --spec FILE"
        )
    data = {k: fingerprint[k] for k in _REBUILT if fingerprint.get(k) is not None}
    data["name"] = name
    if data["kind"] == "tpe":
        data["n_trials"] = max(1, n_trials)
    return parse_spec(data, f"study {name!r} (its stored settings)")


def trial_params(spec: StudySpec, stored: dict[str, Any]) -> dict[str, Any]:
    """A trial's agent-level parameters from its Optuna parameters: the search space's
    reparametrisations applied as when it was asked (:func:`agents.search_space.suggest`)."""
    if spec.kind == "grid":
        return dict(stored)
    import optuna

    from agents.search_space import suggest

    return suggest(optuna.trial.FixedTrial(dict(stored)), spec.search_space_in_effect())


def _check_spec(spec: StudySpec, name: str, fingerprint: dict[str, Any], source: str) -> None:
    if spec.name != name:
        raise ValueError(f"--spec {source}: it is the spec of study {spec.name!r}, not {name!r}")
    ours = spec.fingerprint()
    diff = sorted(k for k in fingerprint if k in ours and fingerprint[k] != ours[k])
    if diff:
        raise ValueError(
            f"--spec {source}: study {name!r} was run with other settings ({', '.join(diff)})"
        )
    from studies.kinds.optuna_study import check_demonstrations

    try:
        check_demonstrations(spec)  # a file that does not fit would fail every validation
    except StudyError as exc:
        raise StudyError(f"--spec {source}: {exc}") from None


def _check_logged(w: Winner, logged: dict[str, str], name: str) -> None:
    """The rebuilt agent configuration must be the one the trial's run logged."""
    for key, value in w.agent.items():
        stored = logged.get(f"agent.{key}")
        # Cut where MLflow does, or at the 500 characters of runs logged before.
        if stored is not None and stored not in (str(value)[:PARAM_LIMIT], str(value)[:500]):
            raise StudyError(
                f"study {name!r}, trial {w.number}: its rebuilt agent.{key} = {str(value)!r} "
                f"is not the {stored!r} its run logged; give the study's spec with --spec FILE"
            )


def stored_test_episodes(client: Any, experiment_id: str, trial_run: str) -> int:
    """The test episodes each seed of a trial ran (0: none), from one of its seed runs."""
    query = (
        f"tags.`{TAG_PARENT}` = '{trial_run}' and tags.`{TAG_KIND}` = '{RUN_SEED}' "
        "and attributes.status = 'FINISHED'"
    )
    runs = client.search_runs([experiment_id], query, max_results=1)
    if not runs or f"{TEST_PREFIX}{SUCCESS_RATE}" not in runs[0].data.metrics:
        return 0
    import pandas as pd

    quiet_artifact_downloads()
    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(runs[0].info.run_id, TEST_FILE, tmp)
        return len(pd.read_parquet(path))


def _trial_run(client: Any, experiment_id: str, run_id: str | None) -> Any | None:
    from mlflow.exceptions import MlflowException

    if run_id is None:
        return None
    try:
        run = client.get_run(run_id)
    except MlflowException:
        return None
    return run if str(run.info.experiment_id) == experiment_id else None


def plan_validation(
    study_name: str,
    storage: str,
    tracking_uri: str,
    *,
    top_k: int,
    seeds: Sequence[int],
    episodes: int | None = None,
    test_episodes: int | None = None,
    spec: StudySpec | None = None,
    spec_source: str = "",
) -> ValidationPlan:
    """Read and check what validating ``study_name``'s ``top_k`` best trials needs.

    Args:
        episodes, test_episodes: per held-out seed (None: the study's own).
        spec: the study's spec (None: rebuilt from what the study stored).

    Raises:
        StudyError, ValueError: bad input or a store that cannot be read (one line);
            nothing is written.
    """
    from studies.kinds.optuna_study import FINGERPRINT_ATTR
    from studies.trials import load_trial_study

    study = load_trial_study(study_name, storage, "validate")
    trials = study.get_trials(deepcopy=False)
    complete = ranked_complete(trials)
    if not complete:
        raise StudyError(
            f"study {study_name!r} has no complete trials to validate ({len(trials)} trials)"
        )
    if top_k > len(complete):
        raise ValueError(
            f"--top-k {top_k}: study {study_name!r} has {len(complete)} complete trials; "
            f"allowed: 1-{len(complete)}"
        )
    fingerprint = study.user_attrs.get(FINGERPRINT_ATTR) or {}
    tuning = study.user_attrs.get("seeds") or fingerprint.get("seeds")
    if not tuning:
        raise StudyError(f"study {study_name!r} did not store its tuning seeds")
    overlap = sorted(set(seeds) & set(tuning))
    if overlap:
        raise ValueError(
            f"--seeds {seeds_text(seeds)}: overlaps the tuning seeds {seeds_text(tuning)} of "
            f"study {study_name!r} (at {seeds_text(overlap)}); held-out seeds must be new"
        )
    rebuilt = spec is None
    if spec is None:
        if fingerprint.get("demos") is not None:
            raise StudyError(
                f"study {study_name!r} trained with demonstrations ({fingerprint['demos']}); "
                "give its spec with --spec FILE (its demos names the file)"
            )
        spec = rebuild_spec(study_name, fingerprint, len(trials))
    else:
        _check_spec(spec, study_name, fingerprint, spec_source)
    client = open_tracking(tracking_uri, create=False)
    experiment = client.get_experiment_by_name(study_name)
    if experiment is None:
        raise StudyError(
            f"study {study_name!r} has no MLflow experiment in {mask_url(tracking_uri)}; "
            "give the store its runs are in with --tracking-uri"
        )
    eid = str(experiment.experiment_id)
    winners = []
    for rank, t in enumerate(complete[:top_k], start=1):
        params = trial_params(spec, t.params)
        agent, env = spec.configs(params)
        run_id = t.user_attrs.get("mlflow_run_id")
        run = _trial_run(client, eid, run_id)
        if run is None:
            raise StudyError(
                f"study {study_name!r}, trial {t.number}: its MLflow run {run_id} is not in "
                f"experiment {study_name!r} of {mask_url(tracking_uri)}"
            )
        a = t.user_attrs
        w = Winner(
            rank,
            t.number,
            float(t.value),
            float(a.get("loss_mean", t.value)),
            float(a.get("loss_ci_low", t.value)),
            float(a.get("loss_ci_high", t.value)),
            params,
            agent.to_dict(),
            env.to_dict(),
            str(run_id),
        )
        _check_logged(w, run.data.params, study_name)
        winners.append(w)
    if test_episodes is None:
        test_episodes = spec.test_episodes
        if rebuilt and "test_episodes" not in fingerprint:  # the trial's seed runs hold it
            test_episodes = stored_test_episodes(client, eid, winners[0].run_id)
    return ValidationPlan(
        study_name,
        storage,
        tracking_uri,
        eid,
        spec,
        tuple(int(s) for s in tuning),
        tuple(sorted(int(s) for s in seeds)),
        spec.episodes if episodes is None else episodes,
        test_episodes,
        tuple(winners),
    )


# ----------------------------------------------------------------- the table


@dataclass(frozen=True)
class ValidationRow:
    """One validated trial: its tuning loss and its held-out loss, each with its CI."""

    tuning_rank: int
    trial: int
    tuning_loss: float
    tuning_ci: tuple[float, float]
    heldout_loss: float | None = None
    heldout_mean: float | None = None
    heldout_ci: tuple[float, float] | None = None
    heldout_rank: int | None = None
    note: str = ""
    """Why there is no held-out loss (diverged, failed, not run)."""
    trial_run: str | None = None
    validation_run: str | None = None


@dataclass(frozen=True)
class ValidationTable:
    """A validation of a study's K best trials on held-out seeds (a summary run's data)."""

    study: str
    key: str
    seeds: tuple[int, ...]
    tuning_seeds: tuple[int, ...]
    episodes: int
    test_episodes: int
    loss: str
    method: str
    confidence: float
    rows: tuple[ValidationRow, ...]
    run_id: str | None = None
    """The summary run that holds it (not part of its stored JSON)."""

    @property
    def top_k(self) -> int:
        return len(self.rows)

    def to_json(self) -> str:
        data = dataclasses.asdict(self)
        del data["run_id"]
        return json.dumps(data, indent=1, sort_keys=True) + "\n"

    @classmethod
    def from_json(cls, text: str, run_id: str | None = None) -> ValidationTable:
        data = json.loads(text)
        rows = []
        for r in data.pop("rows"):
            for key in ("tuning_ci", "heldout_ci"):
                r[key] = None if r[key] is None else tuple(r[key])
            rows.append(ValidationRow(**r))
        for key in ("seeds", "tuning_seeds"):
            data[key] = tuple(data[key])
        return cls(**data, rows=tuple(rows), run_id=run_id)


def rank_heldout(rows: Sequence[ValidationRow]) -> tuple[ValidationRow, ...]:
    """``rows`` with their rank by held-out loss (ties by tuning rank; none without one)."""
    scored = sorted(
        (r for r in rows if r.heldout_loss is not None),
        key=lambda r: (r.heldout_loss, r.tuning_rank),
    )
    rank = {r.trial: i for i, r in enumerate(scored, start=1)}
    return tuple(dataclasses.replace(r, heldout_rank=rank.get(r.trial)) for r in rows)


def validation_row(w: Winner, run: Any | None) -> ValidationRow:
    """The row of winner ``w`` from its validation parent run (None: not run)."""
    base = ValidationRow(w.rank, w.number, w.loss, (w.ci_low, w.ci_high), trial_run=w.run_id)
    if run is None:
        return dataclasses.replace(base, note="not run")
    m, tags = run.data.metrics, run.data.tags
    here = dataclasses.replace(base, validation_run=run.info.run_id)
    if run.info.status == "FINISHED" and tags.get(TAG_STATE) == "COMPLETE":
        return dataclasses.replace(
            here,
            heldout_loss=m[LOSS],
            heldout_mean=m[f"{LOSS}_mean"],
            heldout_ci=(m[f"{LOSS}_ci_low"], m[f"{LOSS}_ci_high"]),
        )
    status = run.info.status
    if status == "FINISHED":  # diverged: a result of its own, kept (deterministic)
        return dataclasses.replace(here, note=tags.get(TAG_FAIL_REASON, "no loss"))
    if status == "FAILED":
        return dataclasses.replace(here, note=f"failed ({tags.get(TAG_FAIL_REASON, 'no reason')})")
    return dataclasses.replace(here, note="interrupted" if status == "KILLED" else "running")


HEADERS = (
    "rank (tuning)",
    "trial",
    "tuning loss",
    "tuning CI",
    "held-out loss",
    "held-out CI",
    "rank (held-out)",
)


def _num(x: float) -> str:
    return f"{x:.6g}"


def table_cells(row: ValidationRow) -> list[str]:
    """A row's cells, in :data:`HEADERS` order (a missing held-out loss says why)."""
    if row.heldout_loss is None or row.heldout_ci is None:
        held = [row.note or "-", "-", "-"]
    else:
        ci = f"[{_num(row.heldout_ci[0])}, {_num(row.heldout_ci[1])}]"
        held = [_num(row.heldout_loss), ci, str(row.heldout_rank)]
    tuning_ci = f"[{_num(row.tuning_ci[0])}, {_num(row.tuning_ci[1])}]"
    return [str(row.tuning_rank), str(row.trial), _num(row.tuning_loss), tuning_ci, *held]


def table_heading(table: ValidationTable) -> str:
    """What the table is, in one sentence."""
    tests = f", {table.test_episodes} test episodes" if table.test_episodes else ""
    best = "its best trial" if table.top_k == 1 else f"its {table.top_k} best trials"
    return (
        f"Held-out validation of study {table.study!r}: {best} trained "
        f"again on seeds {seeds_text(table.seeds)} ({table.episodes} episodes{tests} each; "
        f"tuned on seeds {seeds_text(table.tuning_seeds)})."
    )


def table_note(table: ValidationTable) -> str:
    """How the losses are computed, and which one to quote."""
    return (
        f"Loss ({table.loss}): the upper end of the {table.confidence:.0%} {table.method} "
        "bootstrap CI of the mean seed loss; lower is better. Quote the held-out loss: "
        "the tuning loss of the best trial is optimistic by selection."
    )


def table_markdown(table: ValidationTable) -> str:
    """The table as markdown, with its heading and note."""
    lines = [
        table_heading(table),
        "",
        "| " + " | ".join(HEADERS) + " |",
        "|---:|---:|---:|---|---:|---|---:|",
        *("| " + " | ".join(table_cells(r)) + " |" for r in table.rows),
        "",
        table_note(table),
    ]
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------- the readers


def search_all(client: Any, experiment_id: str, query: str) -> list[Any]:
    """Every run of ``query``, oldest first (all pages)."""
    runs: list[Any] = []
    token = None
    while True:
        page = client.search_runs(
            [experiment_id],
            query,
            max_results=5000,
            order_by=["attributes.start_time ASC"],
            page_token=token,
        )
        runs.extend(page)
        token = page.token
        if not token:
            return runs


def validation_runs(client: Any, experiment_id: str, study: str, key: str) -> dict[int, Any]:
    """The validation parent run of each trial for ``key``: its first FINISHED one, else
    its latest other one (a failure, or a run still going)."""
    query = (
        f"tags.`{TAG_KIND}` = '{RUN_VALIDATION}' and tags.`{TAG_STUDY}` = '{study}' "
        f"and tags.`{TAG_VALIDATION}` = '{key}'"
    )
    out: dict[int, Any] = {}
    for run in search_all(client, experiment_id, query):
        number = int(run.data.tags[TAG_TRIAL])
        kept = out.get(number)
        if kept is None or kept.info.status != "FINISHED":
            out[number] = run
    return out


def read_table(client: Any, run: Any) -> ValidationTable | None:
    """The table a summary run holds (None: it holds none)."""
    if VALIDATION_ROWS_FILE not in {a.path for a in client.list_artifacts(run.info.run_id)}:
        return None
    quiet_artifact_downloads()
    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(run.info.run_id, VALIDATION_ROWS_FILE, tmp)
        return ValidationTable.from_json(Path(path).read_text(), run.info.run_id)


def read_validations(client: Any, experiment_id: str) -> list[ValidationTable]:
    """Every validation table of an experiment, oldest first (FINISHED summary runs)."""
    query = f"tags.`{TAG_KIND}` = '{RUN_VALIDATION_SUMMARY}' and attributes.status = 'FINISHED'"
    tables = [read_table(client, run) for run in search_all(client, experiment_id, query)]
    return [t for t in tables if t is not None]


__all__ = [
    "HEADERS",
    "ValidationPlan",
    "ValidationRow",
    "ValidationTable",
    "Winner",
    "heldout_loss",
    "heldout_random_state",
    "plan_validation",
    "rank_heldout",
    "ranked_complete",
    "read_table",
    "read_validations",
    "rebuild_spec",
    "search_all",
    "seeds_text",
    "stored_test_episodes",
    "table_cells",
    "table_heading",
    "table_markdown",
    "table_note",
    "trial_params",
    "validation_key",
    "validation_row",
    "validation_runs",
]
