"""A population member's MLflow parent run: made by the driver, closed by the member.

The driver makes one parent run per member before Tune starts (:func:`member_runs`),
tagged as a TPE trial's is, with the member's index as its trial number. The member's
trainable records its seed runs and closes its parent run itself, before its last report
(Tune stops a trainable at the report that meets the stop criterion): the hyperparameters
it ended with as params, the loss and its CI, each seed's loss, its schedule and lineage
as artifacts, metric histories and a tag, and ``trial_summary.md``.

A parent run that a killed driver left unfinished with seed runs or params in it was
being recorded when the driver died: at the next start it is closed KILLED and tagged
``interrupted`` with its seed runs, and the member gets a new run (its trial reruns from
its last checkpoint and records again).
"""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path
from typing import Any

from mlflow.entities import Metric, Param

from lander.vocabulary import (
    LINEAGE_FILE,
    LOSS,
    PARAM_PREFIX,
    RUN_TRIAL,
    SCHEDULE_FILE,
    SCHEDULE_PREFIX,
    SCORE_METRIC,
    SCORES_FILE,
    SEED_LOSS_PREFIX,
    TAG_FAIL_REASON,
    TAG_INTERRUPTED,
    TAG_KIND,
    TAG_LINEAGE,
    TAG_PARENT,
    TAG_SCHEDULER,
    TAG_STATE,
    TAG_STUDY,
    TAG_TRIAL,
    TRIAL_SUMMARY_FILE,
)
from studies.kinds.trial_runs import PARAM_LIMIT, close_interrupted_run
from studies.losses import TrialLoss
from studies.pbt_member import MemberState
from studies.run_context import run_tags
from studies.spec import StudySpec

DONE = ("FINISHED", "FAILED")
"""Statuses of a member's parent run that end it (a FAILED member is not rerun)."""
PAUSED = "KILLED"
"""The status of an unfinished member's parent run while its study is stopped."""


def lineage_text(lineage: list[dict[str, int]]) -> str:
    """A lineage as :data:`~lander.vocabulary.TAG_LINEAGE` holds it."""
    if not lineage:
        return "-"
    return "; ".join(f"{c['member']} cloned {c['donor']} at {c['at_episodes']}" for c in lineage)


def _search(client: Any, experiment_id: str, query: str) -> list[Any]:
    return list(client.search_runs([experiment_id], query, max_results=50_000))


def member_runs(client: Any, experiment_id: str, spec: StudySpec) -> dict[int, Any]:
    """Each member's current parent run (the newest one not tagged interrupted)."""
    query = f"tags.`{TAG_KIND}` = '{RUN_TRIAL}' and tags.`{TAG_STUDY}` = '{spec.name}'"
    found: dict[int, Any] = {}
    for run in sorted(_search(client, experiment_id, query), key=lambda r: r.info.start_time):
        if run.data.tags.get(TAG_INTERRUPTED) == "true":
            continue
        found[int(run.data.tags[TAG_TRIAL])] = run
    return found


def prepare_member_runs(
    client: Any, experiment_id: str, spec: StudySpec
) -> tuple[dict[int, str], int]:
    """The parent run of every member, made where missing or reopened where a stopped
    driver closed it (:func:`pause_member_runs`), and how many a killed driver left half
    recorded (closed as interrupted and made anew). Call it only while no member trains."""
    assert spec.pbt is not None
    runs = member_runs(client, experiment_id, spec)
    out: dict[int, str] = {}
    restarted = 0
    for member in range(spec.pbt.population):
        run = runs.get(member)
        if run is not None and run.info.status in (PAUSED, "RUNNING"):
            if _dirty(client, experiment_id, run):
                close_interrupted_run(client, experiment_id, run.info.run_id)
                run, restarted = None, restarted + 1
            elif run.info.status == PAUSED:
                client.update_run(run.info.run_id, status="RUNNING")
        out[member] = (
            run.info.run_id if run is not None else _open(client, experiment_id, spec, member)
        )
    return out, restarted


def pause_member_runs(client: Any, runs: dict[int, str]) -> None:
    """After a stop (Ctrl-C, SIGTERM): close the parent runs of the members that had not
    finished as :data:`PAUSED`, which the next start reopens; a killed driver cannot, and
    leaves them running."""
    for run_id in runs.values():
        if client.get_run(run_id).info.status == "RUNNING":
            client.set_terminated(run_id, PAUSED)


def _dirty(client: Any, experiment_id: str, run: Any) -> bool:
    if run.data.params:
        return True
    return bool(_search(client, experiment_id, f"tags.`{TAG_PARENT}` = '{run.info.run_id}'"))


def _open(client: Any, experiment_id: str, spec: StudySpec, member: int) -> str:
    assert spec.pbt is not None
    run = client.create_run(
        experiment_id,
        run_name=f"member-{member}",
        tags={
            **run_tags(),
            TAG_STUDY: spec.name,
            TAG_TRIAL: str(member),
            TAG_KIND: RUN_TRIAL,
            TAG_SCHEDULER: spec.pbt.scheduler,
        },
    )
    return str(run.info.run_id)


def run_params(spec: StudySpec, params: dict[str, Any], agent: dict[str, Any]) -> dict[str, str]:
    """The params a member's runs carry (as a TPE trial's: its final hyperparameters)."""
    assert spec.pbt is not None
    logged = {
        **{f"{PARAM_PREFIX}{k}": v for k, v in params.items()},
        **{f"agent.{k}": v for k, v in agent.items()},
        "env.scenario": spec.scenario,
        "episodes": spec.episodes,
        "seeds": spec.seed_list,
        "loss": spec.loss,
        "pbt.scheduler": spec.pbt.scheduler,
        "pbt.population": spec.pbt.population,
        "pbt.interval_episodes": spec.pbt.interval_episodes,
        "pbt.quantile": spec.pbt.quantile,
    }
    if spec.pbt.scheduler == "pbt":
        logged["pbt.resample_probability"] = spec.pbt.resample_probability
        logged["pbt.perturbation_factors"] = list(spec.pbt.perturbation_factors)
    return {k: str(v)[:PARAM_LIMIT] for k, v in logged.items()}


def close_member_run(
    client: Any,
    run_id: str,
    state: MemberState,
    params: dict[str, str],
    seed_losses: dict[int, float],
    loss: TrialLoss | None,
    fail_reason: str | None = None,
) -> None:
    """Record a member that trained to the end on its parent run, and end the run."""
    batch = [Param(k, v) for k, v in params.items()]
    ts = int(time.time() * 1000)
    metrics = [Metric(f"{SEED_LOSS_PREFIX}{s}", v, ts, 0) for s, v in sorted(seed_losses.items())]
    if loss is not None:
        metrics.append(Metric(LOSS, loss.value, ts, 0))
        for key in ("mean", "ci_low", "ci_high"):
            metrics.append(Metric(f"{LOSS}_{key}", getattr(loss, key), ts, 0))
    for stretch in state.schedule:
        for name, value in stretch["params"].items():
            if isinstance(value, int | float) and not isinstance(value, bool):
                step = int(stretch["from_episodes"])
                metrics.append(Metric(f"{SCHEDULE_PREFIX}{name}", float(value), ts, step))
    for score in state.scores:
        metrics.append(Metric(SCORE_METRIC, float(score["score"]), ts, int(score["episodes"])))
    client.log_batch(run_id, metrics=metrics, params=batch)  # MLflow splits it into calls
    client.set_tag(run_id, TAG_LINEAGE, lineage_text(state.lineage))
    client.set_tag(run_id, TAG_STATE, "COMPLETE" if fail_reason is None else "FAIL")
    if fail_reason is not None:
        client.set_tag(run_id, TAG_FAIL_REASON, fail_reason[:5000])
    with tempfile.TemporaryDirectory() as tmp:
        for name, data in (
            (SCHEDULE_FILE, state.schedule),
            (LINEAGE_FILE, state.lineage),
            (SCORES_FILE, state.scores),
        ):
            (Path(tmp) / name).write_text(json.dumps(data, indent=1))
            client.log_artifact(run_id, str(Path(tmp) / name))
        summary = Path(tmp) / TRIAL_SUMMARY_FILE
        summary.write_text(member_summary(state, seed_losses, loss, fail_reason))
        client.log_artifact(run_id, str(summary))
    client.set_terminated(run_id, "FINISHED" if fail_reason is None else "FAILED")


def fail_member_run(client: Any, run_id: str, reason: str) -> None:
    """End a member whose training failed (its trial errored), naming why."""
    client.set_tag(run_id, TAG_STATE, "FAIL")
    client.set_tag(run_id, TAG_FAIL_REASON, reason[:5000])
    client.set_terminated(run_id, "FAILED")


def member_summary(
    state: MemberState,
    seed_losses: dict[int, float],
    loss: TrialLoss | None,
    fail_reason: str | None,
) -> str:
    """The member's parent-run summary: schedule, lineage, seed losses, the loss."""
    lines = [f"# Population member {state.member}", ""]
    if fail_reason is not None:
        lines += [f"Fail reason: {fail_reason}", ""]
    names = sorted({k for s in state.schedule for k in s["params"]})
    lines += ["| from episode | trained by | " + " | ".join(names) + " |"]
    lines += ["|---" * (len(names) + 2) + "|"]
    for s in state.schedule:
        values = " | ".join(f"{s['params'].get(n, '')}" for n in names)
        lines.append(f"| {s['from_episodes']} | member {s['member']} | {values} |")
    lines += ["", f"Lineage: {lineage_text(state.lineage)}", "", "| seed | loss |", "|---|---|"]
    lines += [f"| {s} | {v:.6g} |" for s, v in sorted(seed_losses.items())]
    if loss is not None:
        lines += [
            "",
            f"Member loss (upper end of the bootstrap CI of the mean seed loss): "
            f"**{loss.value:.6g}** (mean {loss.mean:.6g}, CI [{loss.ci_low:.6g}, "
            f"{loss.ci_high:.6g}])",
        ]
    return "\n".join(lines) + "\n"


__all__ = [
    "DONE",
    "PAUSED",
    "close_member_run",
    "fail_member_run",
    "lineage_text",
    "member_runs",
    "member_summary",
    "pause_member_runs",
    "prepare_member_runs",
    "run_params",
]
