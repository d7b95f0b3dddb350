"""A TPE or grid trial's MLflow parent run: opened at launch, closed with its result.

The parent run holds the trial's parameters (as logged on every seed run too), and when
the trial is told its loss, the loss and its CI, each seed's loss, its state and fail
reason, and the ``trial_summary.md`` artifact. A trial a stopped driver left is closed as
KILLED and tagged ``interrupted``, with its seed runs.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from mlflow.entities import Metric, Param
from mlflow.utils.validation import MAX_PARAM_VAL_LENGTH
from optuna.trial import FrozenTrial, TrialState

from lander.vocabulary import (
    LOSS,
    PARAM_PREFIX,
    RUN_TRIAL,
    SEED_LOSS_PREFIX,
    TAG_FAIL_REASON,
    TAG_INTERRUPTED,
    TAG_KIND,
    TAG_OPTUNA_STORAGE,
    TAG_PARENT,
    TAG_PRUNED,
    TAG_STATE,
    TAG_STUDY,
    TAG_TRIAL,
    TRIAL_SUMMARY_FILE,
)
from studies.run_context import run_tags
from studies.spec import StudySpec

PARAM_LIMIT = MAX_PARAM_VAL_LENGTH
"""The longest parameter value MLflow stores (6000 characters in MLflow 3); a longer one
is cut to it."""
LOSS_STATS = ("mean", "ci_low", "ci_high")


def open_trial_run(
    client: Any,
    experiment_id: str,
    spec: StudySpec,
    number: int,
    storage_shown: str,
    params: dict[str, Any],
    agent: dict[str, Any],
) -> tuple[str, dict[str, str]]:
    """Create trial ``number``'s parent run with its parameters; returns the run id and
    the parameters as logged (strings of at most :data:`PARAM_LIMIT` characters)."""
    run = client.create_run(
        experiment_id,
        run_name=f"trial-{number}",
        tags={
            **run_tags(),
            TAG_STUDY: spec.name,
            TAG_TRIAL: str(number),
            TAG_KIND: RUN_TRIAL,
            TAG_OPTUNA_STORAGE: storage_shown,
        },
    )
    run_id = str(run.info.run_id)
    logged = {
        **{f"{PARAM_PREFIX}{k}": v for k, v in params.items()},
        **{f"agent.{k}": v for k, v in agent.items()},
        "env.scenario": spec.scenario,
        "episodes": spec.episodes,
        "seeds": spec.seed_list,
        "loss": spec.loss,
    }
    run_params = {k: str(v)[:PARAM_LIMIT] for k, v in logged.items()}
    client.log_batch(run_id, params=[Param(k, v) for k, v in run_params.items()])
    return run_id, run_params


def close_trial_run(client: Any, run_id: str, spec: StudySpec, t: FrozenTrial) -> None:
    """Record a told trial on its parent run and end the run."""
    ts = int(time.time() * 1000)
    metrics = []
    if t.state == TrialState.COMPLETE and t.value is not None:
        metrics.append(Metric(LOSS, t.value, ts, 0))
        for key in LOSS_STATS:
            if f"loss_{key}" in t.user_attrs:
                metrics.append(Metric(f"{LOSS}_{key}", t.user_attrs[f"loss_{key}"], ts, 0))
    for seed, value in t.user_attrs.get("seed_losses", {}).items():
        metrics.append(Metric(f"{SEED_LOSS_PREFIX}{seed}", value, ts, 0))
    if metrics:
        client.log_batch(run_id, metrics=metrics)
    client.set_tag(run_id, TAG_STATE, t.state.name)
    if t.state == TrialState.PRUNED:
        client.set_tag(run_id, TAG_PRUNED, "true")
        if t.value is not None:  # the value it was pruned at
            metrics = [Metric(LOSS, t.value, ts, int(t.user_attrs.get("pruned_at_episode", 0)))]
            client.log_batch(run_id, metrics=metrics)
    if "fail_reason" in t.user_attrs:
        client.set_tag(run_id, TAG_FAIL_REASON, t.user_attrs["fail_reason"][:5000])
    with tempfile.TemporaryDirectory() as tmp:
        summary = Path(tmp) / TRIAL_SUMMARY_FILE
        summary.write_text(trial_summary(spec, t))
        client.log_artifact(run_id, str(summary))
    status = {TrialState.COMPLETE: "FINISHED", TrialState.PRUNED: "KILLED"}.get(t.state, "FAILED")
    client.set_terminated(run_id, status)


def close_interrupted_run(client: Any, experiment_id: str, run_id: str) -> None:
    """End a stopped trial's parent run and its seed runs as KILLED, tagged interrupted."""
    client.set_tag(run_id, TAG_INTERRUPTED, "true")
    client.set_terminated(run_id, "KILLED")
    children = client.search_runs([experiment_id], f"tags.{TAG_PARENT} = '{run_id}'")
    for child in children:
        client.set_tag(child.info.run_id, TAG_INTERRUPTED, "true")
        if child.info.status == "RUNNING":
            client.set_terminated(child.info.run_id, "KILLED")


def trial_summary(spec: StudySpec, t: FrozenTrial) -> str:
    """The trial's parent-run artifact: parameters, seed losses, the loss and its CI."""
    lines = [f"# Study {spec.name!r}, trial {t.number}", "", f"State: {t.state.name}", ""]
    if "fail_reason" in t.user_attrs:
        lines += [f"Fail reason: {t.user_attrs['fail_reason']}", ""]
    lines += ["| parameter | value |", "|---|---|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(t.params.items())]
    seeds = t.user_attrs.get("seed_losses", {})
    lines += ["", f"| seed | loss ({spec.loss}) |", "|---|---|"]
    lines += [f"| {s} | {v:.6g} |" for s, v in seeds.items()]
    if t.state == TrialState.COMPLETE and t.value is not None:
        b = spec.bootstrap
        lines += [
            "",
            f"Trial loss (upper end of the {b.confidence:.0%} {b.method} bootstrap CI of the "
            f"mean seed loss): **{t.value:.6g}**",
            "",
            f"Mean {t.user_attrs.get('loss_mean', float('nan')):.6g}, CI "
            f"[{t.user_attrs.get('loss_ci_low', float('nan')):.6g}, "
            f"{t.user_attrs.get('loss_ci_high', float('nan')):.6g}]",
        ]
    return "\n".join(lines) + "\n"


__all__ = ["close_interrupted_run", "close_trial_run", "open_trial_run", "trial_summary"]
