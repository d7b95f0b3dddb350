"""The unit of work of a TPE or grid study: train a batch of seeds of one trial, record them.

:func:`train_seed_batch` is a plain function (the engine runs it as a Ray task). It trains
the seeds with the batched trainer, evaluates them if asked, writes one MLflow child run
per seed (tagged with the trial's parent run) with its metric histories and artifacts, and
returns each seed's loss. It never touches the Optuna storage: only the driver does. The
seed's network is saved as :func:`lander.vocabulary.network_file` of the experiment's
scheme (``qnetwork.pt`` in an experiment stored before the scheme tag).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import time
from collections.abc import Generator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pandas as pd
from mlflow.entities import Metric, Param
from mlflow.tracking import MlflowClient

from agents.registry import Checkpoints, TrainOutput, kind_of
from lander.config import EnvConfig, stored_env
from lander.demo_file import load_demonstrations
from lander.vocabulary import (
    CURVE_COLUMNS,
    CURVE_FILE,
    DIVERGED_AT,
    EPISODE_PREFIX,
    GLIDESLOPE_RATE,
    LEARNING_CURVE_FILE,
    LOSS,
    RUN_SEED,
    SCHEME,
    SUCCESS_RATE,
    TAG_DIVERGED,
    TAG_KIND,
    TAG_NODE,
    TAG_PARENT,
    TAG_PRUNED,
    TAG_SEED,
    TAG_STUDY,
    TAG_TRIAL,
    TERMINAL_METRICS,
    TEST_FILE,
    TEST_PREFIX,
    TEST_TABLE_FILE,
    TRAJECTORY_FILE,
    network_file,
)
from studies.losses import seed_loss
from studies.run_context import run_tags

#: Training steps between the checks of a reporting task (a few episodes of every seed).
REPORT_STRETCH_STEPS = 1000


@dataclass
class SeedTask:
    """Everything a worker needs; plain data so that it travels to any Ray node."""

    study: str
    preset: str
    trial: int
    seeds: list[int]
    agent: dict[str, Any]
    env: dict[str, Any]
    episodes: int
    loss: str
    loss_last_n: int
    test_episodes: int
    threads: int
    tracking_uri: str
    experiment_id: str
    parent_run_id: str
    demos: str | None = None
    test_env: dict[str, Any] = field(default_factory=dict)
    run_params: dict[str, str] = field(default_factory=dict)
    """The trial's parameters as logged on its parent run; logged on every seed run too."""
    scheme: int = SCHEME
    """The experiment's scheme (:func:`lander.vocabulary.stored_scheme`): which name the
    seed's network artifact gets."""
    checkpoint_dir: str | None = None
    """Where the seeds' training checkpoints (None: none); a rerun task resumes there."""
    checkpoint_every_steps: int = 50_000


@dataclass
class SeedTaskResult:
    seed_losses: dict[int, float] = field(default_factory=dict)
    diverged: dict[int, int] = field(default_factory=dict)
    env_steps: int = 0
    seconds: float = 0.0


def train_seed_batch(task: SeedTask) -> SeedTaskResult:
    """Train ``task.seeds`` together, log each seed as an MLflow child run, return losses."""
    t0 = time.perf_counter()
    kind, agent, env, demos = setup_task(task)
    started = _now()
    if task.checkpoint_dir is not None and kind.checkpoints is not None:
        result = _train_from_checkpoints(task, kind.checkpoints, agent, env, demos)
    else:
        result = kind.train(agent, env, task.seeds, task.episodes, demos)
    return record_seeds(task, kind, env, result, started, t0)


@dataclass(frozen=True)
class CurveReport:
    """What a reporting seed task yields every ``report_every`` episodes (for pruning, or
    for the progress bar)."""

    episodes: int
    """Every seed of the task that has not diverged has finished this many episodes."""
    seed_losses: dict[int, float]
    """Seed -> the study's loss on its learning curve up to ``episodes`` (empty in a
    progress report)."""
    rows: list[dict[str, Any]] = field(default_factory=list)
    """The curve rows (seed, episode, return, ...) of the episodes after the previous
    report's count up to ``episodes``, so that the driver can record a cancelled task's
    curves as far as its reports went."""


def train_seed_batch_reporting(
    task: SeedTask, report_every: int, curves: bool = True
) -> Generator[CurveReport, None, SeedTaskResult]:
    """:func:`train_seed_batch` that yields a :class:`CurveReport` every ``report_every``
    episodes (a Ray streaming task: the driver prunes on them and may cancel it, or only
    shows how far training is). ``curves=False`` sends the episode counts alone, without
    the losses so far and the curve rows a pruner needs.

    Needs an agent kind with a resumable trainer (it trains in short stretches). It logs
    nothing to MLflow until it has trained to the end: a cancel (run it paced, see
    :attr:`studies.kind.Unit.paced`) lands in training or at a report, and the driver
    records the curves the reports carried (:func:`record_partial`).
    """
    t0 = time.perf_counter()
    kind, agent, env, demos = setup_task(task)
    checkpoints = kind.checkpoints
    if checkpoints is None:
        raise ValueError(f"the {kind.name} agent cannot report learning curves (no stepping)")
    started = _now()
    trainer = _trainer(task, checkpoints, agent, env, demos)
    folder = task.checkpoint_dir
    milestone = report_every
    saved_at = trainer.global_step
    sent = dict.fromkeys(task.seeds, 0)  # per seed: the last episode a report carried
    while True:
        counts, returns = _curves(trainer)
        live = [s for s in task.seeds if s not in trainer.diverged]
        while (
            live and milestone <= task.episodes and all(counts.get(s, 0) >= milestone for s in live)
        ):
            losses = {
                s: seed_loss(returns[s][:milestone], task.loss, task.loss_last_n)
                for s in (live if curves else ())
            }
            rows = [
                dict(r)
                for r in (trainer.rows if curves else ())
                if sent[int(r["seed"])] < int(r["episode"]) <= milestone
            ]
            sent = dict.fromkeys(task.seeds, milestone)
            yield CurveReport(milestone, losses, rows)
            milestone += report_every
        if trainer.finished:
            break
        trainer.run(max_steps=REPORT_STRETCH_STEPS)
        every = task.checkpoint_every_steps
        if folder is not None and trainer.global_step // every > saved_at // every:
            trainer.save_checkpoint(folder)
            saved_at = trainer.global_step
    if folder is not None:
        trainer.save_checkpoint(folder)
    return record_seeds(task, kind, env, checkpoints.output(trainer), started, t0)


def setup_task(task: SeedTask) -> tuple[Any, Any, EnvConfig, Any]:
    """The task's agent kind, agent and environment configs and demonstrations."""
    import torch

    torch.set_num_threads(task.threads)
    kind = kind_of(task.preset)
    agent = kind.config_from_dict(task.agent)
    env = stored_env(task.env, task.scheme)  # a stored study's own definitions
    demos = load_demonstrations(task.demos) if task.demos else None
    return kind, agent, env, demos


def _curves(trainer: Any) -> tuple[dict[int, int], dict[int, list[float]]]:
    """Per seed: finished episodes and their returns, in order."""
    returns: dict[int, list[float]] = {}
    for row in trainer.rows:
        returns.setdefault(int(row["seed"]), []).append(float(row["return"]))
    return {s: len(r) for s, r in returns.items()}, returns


def _seed_run(client: MlflowClient, task: SeedTask, seed: int, started: int) -> str:
    run = client.create_run(
        task.experiment_id,
        run_name=f"trial-{task.trial}-seed-{seed}",
        start_time=started,  # the seeds train together: the batch's training time
        tags={
            **run_tags(),
            TAG_PARENT: task.parent_run_id,
            TAG_STUDY: task.study,
            TAG_TRIAL: str(task.trial),
            TAG_SEED: str(seed),
            TAG_KIND: RUN_SEED,
            TAG_NODE: _node_id(),
        },
    )
    return str(run.info.run_id)


def _log_params_and_metrics(
    client: MlflowClient, run_id: str, task: SeedTask, seed: int, metrics: list[Metric]
) -> None:
    run_params = {**task.run_params, "seed": str(seed), "episodes": str(task.episodes)}
    params = [Param(k, v) for k, v in run_params.items()]
    client.log_batch(run_id, metrics=metrics, params=params)  # MLflow splits it into calls


def record_partial(task: SeedTask, rows: list[dict[str, Any]]) -> None:
    """A cancelled task's seeds as seed runs tagged pruned (status KILLED), each with its
    learning curve so far (``rows``: the curve rows its reports carried). The driver calls
    it: the cancelled task itself never writes."""
    from agents.dqn import curve_frame

    client = MlflowClient(task.tracking_uri)
    frame = curve_frame(rows)
    started = _now()
    for seed in task.seeds:
        run_id = _seed_run(client, task, seed, started)
        curve = frame[frame.seed == seed] if "seed" in frame else frame
        _log_params_and_metrics(client, run_id, task, seed, _curve_metrics(curve))
        client.set_tag(run_id, TAG_PRUNED, "true")
        client.set_terminated(run_id, "KILLED", end_time=_now())


def record_seeds(
    task: SeedTask, kind: Any, env: EnvConfig, result: TrainOutput, started: int, t0: float
) -> SeedTaskResult:
    """Test the trained seeds if asked and log each as an MLflow child run (under the
    task's parent run); ``started`` is the runs' start time (ms, when training began) and
    ``t0`` the ``perf_counter`` at the task's start. Every trainer's output is recorded
    here: a seed batch's and each member's of a population program."""
    client = MlflowClient(task.tracking_uri)
    frame = result.episodes
    if "seed" not in frame:  # every seed diverged before its first episode ended
        frame = pd.DataFrame({c: pd.Series(dtype="float64") for c in CURVE_COLUMNS})
    out = SeedTaskResult(env_steps=int(frame["steps"].sum()))
    extra: dict[str, dict[str, Any]] = {}
    for i, seed in enumerate(task.seeds):
        curve = frame[frame.seed == seed]
        run_id = _seed_run(client, task, seed, started)
        metrics = _curve_metrics(curve)
        if seed in result.diverged:
            out.diverged[seed] = result.diverged[seed]
            metrics.append(Metric(DIVERGED_AT, result.diverged[seed], _now(), 0))
        else:
            loss = seed_loss(curve["return"].to_numpy(), task.loss, task.loss_last_n)
            out.seed_losses[seed] = loss
            metrics.append(Metric(LOSS, loss, _now(), 0))
            if task.test_episodes > 0:
                test_env = env.replace(**task.test_env) if task.test_env else env
                table, test_frame = kind.evaluate(
                    result.policies[i], task.test_episodes, test_env, seed
                )
                metrics.extend(_table_metrics(table))
                extra[run_id] = {
                    TEST_FILE: test_frame,
                    TRAJECTORY_FILE: example_trajectory(
                        result.policies[i], test_env, kind.continuous, seed
                    ),
                    TEST_TABLE_FILE: test_table_markdown(table, seed, task.test_episodes),
                }
        _log_params_and_metrics(client, run_id, task, seed, metrics)
        _log_artifacts(
            client,
            run_id,
            curve,
            {network_file(seed, task.scheme): result.weights[i]},
            extra.get(run_id, {}),
            f"study {task.study}, trial {task.trial}, seed {seed}",
        )
        status = "FAILED" if seed in result.diverged else "FINISHED"
        if seed in result.diverged:
            client.set_tag(run_id, TAG_DIVERGED, "true")
        client.set_terminated(run_id, status, end_time=_now())  # after its tests and logs
    if task.checkpoint_dir is not None:  # every seed is logged: the checkpoints are spent
        shutil.rmtree(task.checkpoint_dir, ignore_errors=True)
    out.seconds = time.perf_counter() - t0
    return out


def _trainer(
    task: SeedTask, checkpoints: Checkpoints, agent: Any, env: EnvConfig, demos: Any
) -> Any:
    """A trainer for the task: resumed from ``task.checkpoint_dir`` if one is stored there,
    else new. The folder is named after the work (:func:`checkpoint_key`), so a stored
    checkpoint that does not match the task means a damaged store: refused, not
    overwritten."""
    if task.checkpoint_dir is None:
        return checkpoints.start(agent, env, task.seeds, task.episodes, demos)
    folder = Path(task.checkpoint_dir)
    if checkpoints.holds_one(folder):
        trainer = checkpoints.resume(folder, demos, lambda text: None)
        problems = Checkpoints.differences(trainer, agent, env, task.seeds, task.episodes)
        if problems:
            raise ValueError(f"{folder}: the checkpoint is not this task's: {'; '.join(problems)}")
        return trainer
    folder.mkdir(parents=True, exist_ok=True)
    return checkpoints.start(agent, env, task.seeds, task.episodes, demos)


def _train_from_checkpoints(
    task: SeedTask, checkpoints: Checkpoints, agent: Any, env: EnvConfig, demos: Any
) -> TrainOutput:
    """Train the seeds with checkpoints in ``task.checkpoint_dir`` (see :func:`_trainer`)."""
    trainer = _trainer(task, checkpoints, agent, env, demos)
    trainer.run(
        checkpoint_dir=task.checkpoint_dir, checkpoint_every_steps=task.checkpoint_every_steps
    )
    return checkpoints.output(trainer)


def checkpoint_key(task: SeedTask) -> str:
    """A name for the work of ``task``: the same agent, environment, seeds, episodes and
    demonstration file give the same name (whichever trial number asks for it)."""
    work = {
        "preset": task.preset,
        "agent": task.agent,
        "env": task.env,
        "seeds": task.seeds,
        "episodes": task.episodes,
        "demos": None if task.demos is None else Path(task.demos).name,
    }
    digest = hashlib.sha256(json.dumps(work, sort_keys=True).encode()).hexdigest()
    return f"seeds-{task.seeds[0]}-{task.seeds[-1]}-{digest[:16]}"


def _node_id() -> str:
    """The Ray node this task runs on ('local' outside Ray)."""
    try:
        import ray

        if ray.is_initialized():
            return str(ray.get_runtime_context().get_node_id())
    except Exception:  # never fail a run for a tag
        pass
    return "local"


def _now() -> int:
    return int(time.time() * 1000)


def _curve_metrics(curve: Any) -> list[Metric]:
    ts = _now()
    metrics = []
    columns = [("return", "return"), ("steps", "steps"), ("epsilon", "epsilon")]
    if "mean_loss" in curve:
        columns.append(("mean_td_loss", "mean_loss"))  # per episode, NaN before updates
    for key, column in columns:
        if column not in curve:
            continue
        for episode, value in zip(curve["episode"], curve[column], strict=True):
            metrics.append(Metric(f"{EPISODE_PREFIX}{key}", float(value), ts, int(episode)))
    return metrics


def _table_metrics(table: Any) -> list[Metric]:
    ts = _now()
    out = []
    for (label, row), key in zip(table.iterrows(), TERMINAL_METRICS, strict=True):
        del label
        for stat in ("mean", "min", "max", "std"):
            out.append(Metric(f"{TEST_PREFIX}{stat}_{key}", float(row[stat]), ts, 0))
    for rate in (SUCCESS_RATE, GLIDESLOPE_RATE):
        out.append(Metric(f"{TEST_PREFIX}{rate}", table.attrs[rate], ts, 0))
    return out


def test_table_markdown(table: Any, seed: int, n_episodes: int) -> str:
    """The seed's terminal-state test table as markdown (previewable in the MLflow UI)."""
    lines = [
        f"# Test episodes of seed {seed} ({n_episodes} greedy episodes)",
        "",
        "| quantity | mean | min | max | std |",
        "|---|---|---|---|---|",
    ]
    for label, row in table.iterrows():
        stats = " | ".join(f"{float(row[s]):.4g}" for s in ("mean", "min", "max", "std"))
        lines.append(f"| {label} | {stats} |")
    lines += [
        "",
        f"Success rate: {table.attrs['success_rate']:.3f}; "
        f"glideslope rate: {table.attrs['glideslope_rate']:.3f}",
    ]
    return "\n".join(lines) + "\n"


def learning_curve_png(curve: Any, path: Path, title: str) -> None:
    """The seed's episode returns (and mean TD loss, if any) as a PNG."""
    learning_curve_figure(curve, title).savefig(path, dpi=90)


def learning_curve_figure(curve: Any, title: str) -> Any:
    """The figure of :func:`learning_curve_png` (a matplotlib ``Figure``, Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    has_loss = "mean_loss" in curve
    fig = Figure(figsize=(7, 5 if has_loss else 3.2))
    axes = fig.subplots(2 if has_loss else 1, 1, sharex=True, squeeze=False)[:, 0]
    axes[0].plot(curve["episode"], curve["return"], lw=1.0)
    axes[0].set_ylabel("episode return")
    axes[0].set_title(title)
    if has_loss:
        axes[1].plot(curve["episode"], curve["mean_loss"], lw=1.0, color="tab:red")
        axes[1].set_ylabel("mean TD loss")
        loss = curve["mean_loss"].dropna()
        # A loss that falls by decades reads on a log axis; one within a decade on a linear
        # one (a log axis over less than a decade has no major tick to label).
        if len(loss) and float(loss.min()) > 0 and float(loss.max()) > 10 * float(loss.min()):
            axes[1].set_yscale("log")
    axes[-1].set_xlabel("episode")
    fig.tight_layout()
    return fig


def example_trajectory(policy: Any, config: EnvConfig, continuous: bool, seed: int) -> Any:
    """One greedy episode's states and commanded thrust, step by step (for the report)."""
    import numpy as np
    import pandas as pd

    from lander.env import PoweredDescentEnv

    env = PoweredDescentEnv(config=config, continuous=continuous)
    obs, info = env.reset(seed=seed)
    rows = []
    t = 0.0
    while True:
        action = np.asarray(policy(obs[None]))[0]
        obs, _, terminated, truncated, info = env.step(action if continuous else int(action))
        t += config.dt_s
        row = {"t_s": t, "mass_kg": float(info["mass"])}
        for k, axis in enumerate("xyz"):
            row[f"r{axis}_m"] = float(info["position"][k])
            row[f"v{axis}_mps"] = float(info["velocity"][k])
            row[f"T{axis}_n"] = float(info["thrust"][k])
        rows.append(row)
        if terminated or truncated:
            return pd.DataFrame(rows)


def _log_artifacts(
    client: MlflowClient,
    run_id: str,
    curve: Any,
    networks: dict[str, dict[str, Any]],
    frames: dict[str, Any],
    title: str = "",
) -> None:
    """The seed run's artifacts: ``frames`` (tables and texts by file name), its learning
    curve as a figure and a table, and ``networks`` (tensors by file name)."""
    with tempfile.TemporaryDirectory() as tmp:
        for name, frame in frames.items():
            if isinstance(frame, str):
                (Path(tmp) / name).write_text(frame)
            else:
                frame.to_parquet(Path(tmp) / name, index=False)
            client.log_artifact(run_id, str(Path(tmp) / name))
        figure = Path(tmp) / LEARNING_CURVE_FILE
        learning_curve_png(curve, figure, f"{title}")
        client.log_artifact(run_id, str(figure))
        episodes = Path(tmp) / CURVE_FILE
        curve.to_parquet(episodes, index=False)
        client.log_artifact(run_id, str(episodes))
        import torch

        for name, tensors in networks.items():
            torch.save(tensors, Path(tmp) / name)
            client.log_artifact(run_id, str(Path(tmp) / name))


__all__ = ["SeedTask", "SeedTaskResult", "record_seeds", "setup_task", "train_seed_batch"]
