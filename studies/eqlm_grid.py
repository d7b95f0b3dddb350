"""The chapter-6 grid (§6.3.2): P pretraining runs x I initialisations x S update seeds.

Pretraining runs (DQN with demonstrations) are trained once, as one batch in one Ray task,
and stored as MLflow runs whose artifact ``pretrained.pt`` holds the networks and a sample
of each run's replay memory. Every cell (pretrain p, init i, seed s) is an EQLM agent;
the cells of one pretraining run are batched in Ray tasks of ``cells_per_task`` agents,
which run E online training episodes and then T test episodes with online updates and
record the cell's summary metrics on its own MLflow run (tags ``pretrain``, ``init``,
``seed``; parent: the init run, whose parent is the pretrain run). Re-running skips the
pretraining runs and cells that already finished.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from mlflow.entities import Metric
from mlflow.tracking import MlflowClient
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from lander.stats import reward_hacking
from studies.errors import StudyError
from studies.spec import SpecError, format_validation_errors, read_toml
from studies.stores import open_tracking

SUMMARY_KEYS = ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg")


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PretrainSpec(_M):
    preset: str = "pretraining"
    scenario: str = "disturbed"
    overrides: dict[str, Any] = Field(default_factory=dict)
    env_overrides: dict[str, Any] = Field(default_factory=dict)
    runs: int = Field(8, ge=1)
    episodes: int = Field(10_000, ge=1)
    demos: str | None = None


class EQLMSpec(_M):
    init: Literal["regularised", "thesis"] = "regularised"
    gamma_bar: float = Field(1e-3, gt=0)
    n_init: int = Field(1000, ge=1)
    n_step: int = Field(4, ge=1)
    k_agent: int = Field(18, ge=0)
    k_random: int = Field(18, ge=0)


class GridSpec(_M):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    kind: Literal["eqlm-grid"]
    pretrain: PretrainSpec = PretrainSpec()
    eqlm: EQLMSpec = EQLMSpec()
    inits: int = Field(8, ge=1)
    seeds: int = Field(8, ge=1)
    eqlm_episodes: int = Field(500, ge=1)
    test_episodes: int = Field(500, ge=1)
    cells_per_task: int = Field(8, ge=1)
    """Agents per Ray task; 8 ran fastest per agent here (benchmarks/grid_throughput.py)."""
    threads_per_task: int = Field(1, ge=1)
    tracking_uri: str | None = None


def summarise(frame: Any) -> dict[str, float]:
    """A cell's summary of its test episodes: mean and max of the terminal states, and the
    success and glideslope rates (what `lander pareto` and the report read)."""
    out = {
        f"{stat}_{k}": float(getattr(frame[k], stat)())
        for k in SUMMARY_KEYS
        for stat in ("mean", "max")
    }
    out["success_rate"] = float(frame["success"].mean())
    out["glideslope_rate"] = float(frame["glideslope_ok"].mean())
    # The reward-hacking counts of every test table (read back by the report).
    out.update({k: float(v) for k, v in reward_hacking(frame).items()})
    out["episodes"] = float(len(frame))
    return out


def parse_grid_spec(data: dict[str, Any], source: str = "<spec>") -> GridSpec:
    try:
        spec = GridSpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_errors(source, exc)) from None
    from agents.config import PRESETS

    if spec.pretrain.preset not in PRESETS:
        raise SpecError(
            f"{source}: pretrain.preset: {spec.pretrain.preset!r} is not a DQN "
            f"preset; allowed: {sorted(PRESETS)}"
        )
    return spec


def load_grid_spec(path: str | Path) -> GridSpec:
    """Read and validate an eqlm-grid spec; errors name the file and the field."""
    return parse_grid_spec(read_toml(path), str(path))


# ------------------------------------------------------------------------ tasks


class EpisodeCounter:
    """A Ray actor the pretraining task reports its episodes to (the driver's progress)."""

    def __init__(self) -> None:
        self.episodes = 0

    def set(self, episodes: int) -> None:
        self.episodes = episodes

    def get(self) -> int:
        return self.episodes


def pretrain_task(
    spec: dict[str, Any],
    runs: list[int],
    tracking_uri: str,
    experiment_id: str,
    counter: Any = None,
) -> dict[int, str]:
    """Train pretraining runs ``runs`` as one batch; one MLflow run each; returns ids.

    ``counter`` (an :class:`EpisodeCounter` actor) is told the episodes finished so far,
    summed over the runs, while they train.
    """
    import torch

    from agents.config import get_preset
    from agents.dqn import DQNTrainer
    from lander.config import make_config
    from lander.demo_file import load_demonstrations

    g = GridSpec.model_validate(spec)
    torch.set_num_threads(g.threads_per_task)
    p = g.pretrain
    env = make_config(p.scenario, **p.env_overrides)
    demos = load_demonstrations(p.demos) if p.demos else None
    config = get_preset(p.preset, **p.overrides)
    if demos is None and config.k_demo > 0:
        config = config.replace(k_demo=0)
    trainer = DQNTrainer(config, env, runs, p.episodes, demos)

    def report(t: DQNTrainer, steps_per_s: float) -> None:
        if counter is not None:
            counter.set.remote(sum(min(n, p.episodes) for n in t.episode_count))

    trainer.run(progress=report, progress_every_steps=200)
    report(trainer, 0.0)
    result = trainer.result()
    client = MlflowClient(tracking_uri)
    ids = {}
    for i, run_index in enumerate(runs):
        run = client.create_run(
            experiment_id,
            run_name=f"pretrain-{run_index}",
            tags={"lander.kind": "pretrain", "lander.pretrain": str(run_index)},
        )
        curve = result.episodes[result.episodes.seed == run_index]
        ts = int(time.time() * 1000)
        metrics = [
            Metric("episode_return", float(r), ts, int(e))
            for e, r in zip(curve["episode"], curve["return"], strict=True)
        ]
        for start in range(0, len(metrics), 1000):
            client.log_batch(run.info.run_id, metrics=metrics[start : start + 1000])
        size = trainer.memory.size
        take = min(size, 20_000)
        state = {
            "params": [t[i].clone() for t in result.params],
            "target": [t[i].clone() for t in trainer.target],
            "replay": {
                k: getattr(trainer.memory, k)[i, :take].clone()
                for k in ("obs", "action", "reward", "next_obs", "done")
            },
            "env": env.to_dict(),
        }
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "pretrained.pt"
            torch.save(state, path)
            client.log_artifact(run.info.run_id, str(path))
        client.set_terminated(run.info.run_id, "FINISHED")
        ids[run_index] = run.info.run_id
    return ids


def build_agents(
    g: GridSpec,
    client: MlflowClient,
    pretrain: int,
    pretrain_run_id: str,
    cells: list[tuple[int, int]],
    env_overrides: dict[str, Any] | None = None,
) -> tuple[Any, Any]:
    """EQLM agents for (init, seed) cells of one stored pretraining run, and their env."""
    import torch

    from agents.eqlm_agent import EQLMAgents, EQLMConfig, Memory, random_memory
    from lander.config import EnvConfig

    with tempfile.TemporaryDirectory() as tmp:
        state = torch.load(
            client.download_artifacts(pretrain_run_id, "pretrained.pt", tmp), weights_only=True
        )
    env = EnvConfig.from_dict(state["env"])
    if env_overrides:
        env = env.replace(**env_overrides)
    rep = state["replay"]
    agent_mem = Memory(
        rep["obs"].numpy(),
        rep["action"].numpy(),
        rep["reward"].double().numpy(),
        rep["next_obs"].numpy(),
        rep["done"].double().numpy(),
    )
    rand_mem = random_memory(
        max(3 * g.eqlm.n_init, 2000), seed=10_000 + pretrain, observation=env.observation
    )
    demo_mem = agent_mem
    if g.pretrain.demos:
        from lander.demo_file import load_demonstrations

        d = load_demonstrations(g.pretrain.demos)
        demo_mem = Memory(d.obs, d.action, d.reward, d.next_obs, d.terminated.astype(float))
    n = len(cells)
    params = [p[None].repeat(n, *([1] * p.dim())) for p in state["params"]]
    target = [p[None].repeat(n, *([1] * p.dim())) for p in state["target"]]
    e = g.eqlm
    config = EQLMConfig(
        n_step=e.n_step,
        k_agent=e.k_agent,
        k_random=e.k_random,
        gamma=0.926,
        init=e.init,
        gamma_bar=e.gamma_bar,
        n_init=e.n_init,
    )
    agents = EQLMAgents.from_pretrained(
        params,
        target,
        config,
        agent_mem,
        rand_mem,
        demo_mem,
        init_seeds=[pretrain * 1000 + i for i, _ in cells],
        update_seeds=[pretrain * 1_000_000 + i * 1000 + s for i, s in cells],
    )
    return agents, env


def cells_task(
    spec: dict[str, Any],
    pretrain: int,
    pretrain_run_id: str,
    cells: list[tuple[int, int, str]],
    tracking_uri: str,
    experiment_id: str,
) -> int:
    """Run the EQLM cells (init, seed, init_run_id) of one pretraining run as one batch."""
    import torch

    from agents.eqlm_agent import run_online

    g = GridSpec.model_validate(spec)
    torch.set_num_threads(g.threads_per_task)
    client = MlflowClient(tracking_uri)
    agents, env = build_agents(g, client, pretrain, pretrain_run_id, [(i, s) for i, s, _ in cells])
    env_seeds = [pretrain * 1_000_000 + i * 1000 + s for i, s, _ in cells]
    run_online(agents, env, g.eqlm_episodes, env_seeds)
    test = run_online(agents, env, g.test_episodes, [x + 500_000_000 for x in env_seeds])
    ts = int(time.time() * 1000)
    for agent, (init, seed, init_run) in enumerate(cells):
        frame = test[test.agent == agent]
        metrics = [Metric(f"test_{k}", v, ts, 0) for k, v in summarise(frame).items()]
        failed = agent in agents.failed
        run = client.create_run(
            experiment_id,
            run_name=f"cell-{pretrain}-{init}-{seed}",
            tags={
                "lander.kind": "cell",
                "lander.pretrain": str(pretrain),
                "lander.init": str(init),
                "lander.seed": str(seed),
                "mlflow.parentRunId": init_run,
                "lander.pretrain_run": pretrain_run_id,
            },
        )
        client.log_batch(run.info.run_id, metrics=metrics)
        if failed:
            client.set_tag(run.info.run_id, "lander.fail_reason", agents.failed[agent])
        client.set_terminated(run.info.run_id, "FAILED" if failed else "FINISHED")
    return len(cells)


# ----------------------------------------------------------------------- driver


def _finished(client: MlflowClient, eid: str, kind: str) -> list[Any]:
    return [
        r
        for r in client.search_runs([eid], f"tags.`lander.kind` = '{kind}'", max_results=50_000)
        if r.info.status == "FINISHED"
    ]


def _pretrain(
    data: dict[str, Any],
    missing: list[int],
    tracking_uri: str,
    eid: str,
    spec: GridSpec,
    progress: Progress | None,
) -> dict[int, str]:
    """Train the missing pretraining runs in one Ray task, reporting episodes as they go."""
    import ray

    total = len(missing) * spec.pretrain.episodes
    remote = ray.remote(num_cpus=spec.threads_per_task, max_retries=0)(pretrain_task)
    if progress is None:
        return dict(ray.get(remote.remote(data, missing, tracking_uri, eid)))
    progress("pretrain", 0, total)
    actor: Any = ray.remote(num_cpus=0)(EpisodeCounter)
    counter: Any = actor.remote()
    try:
        ref = remote.remote(data, missing, tracking_uri, eid, counter)
        while True:
            ready, _ = ray.wait([ref], timeout=1.0)
            progress("pretrain", int(ray.get(counter.get.remote())), total)
            if ready:
                ids: dict[int, str] = ray.get(ref)
                progress("pretrain", total, total)
                return ids
    finally:
        ray.kill(counter)


Progress = Callable[[str, int, int], None]
"""``progress(phase, done, total)``: phase ``"pretrain"`` counts pretraining episodes
(summed over the runs being trained), phase ``"cells"`` counts finished cells."""


def check_refine(spec: GridSpec, refine: tuple[int, int] | None, extra_seeds: int) -> None:
    """Raise a one-line :class:`StudyError` unless ``refine`` names a cell of the grid."""
    if refine is None:
        return
    p, i = refine
    if not (0 <= p < spec.pretrain.runs and 0 <= i < spec.inits):
        raise StudyError(
            f"--refine {p},{i}: no such (pretrain, init) pair in grid {spec.name!r}; "
            f"pretrain in 0..{spec.pretrain.runs - 1}, init in 0..{spec.inits - 1}"
        )
    if extra_seeds < 1:
        raise StudyError(f"--extra-seeds {extra_seeds}: must be >= 1")


def run_grid(
    spec: GridSpec,
    tracking_uri: str,
    root: Path,
    ray_address: str | None = None,
    progress: Progress | None = None,
    refine: tuple[int, int] | None = None,
    extra_seeds: int = 32,
) -> dict[str, Any]:
    """Run (or finish) the grid; returns counts and where the runs are.

    With ``refine=(pretrain, init)``, also run ``extra_seeds`` more update seeds for that
    pair (seeds S .. S + extra_seeds - 1, Table 6.3); rerunning skips them like any cell.
    """
    import ray

    from studies.engine import ensure_ray

    check_refine(spec, refine, extra_seeds)
    if spec.pretrain.demos is not None and not Path(spec.pretrain.demos).is_file():
        raise StudyError(f"pretrain.demos = {spec.pretrain.demos!r} does not exist")
    client = open_tracking(tracking_uri)
    ensure_ray(ray_address)
    exp = client.get_experiment_by_name(spec.name)
    if exp is None:
        art = (root / "mlartifacts" / spec.name).resolve()
        art.mkdir(parents=True, exist_ok=True)
        location = None if tracking_uri.startswith("http") else art.as_uri()
        eid = str(
            client.create_experiment(
                spec.name, artifact_location=location, tags={"lander.kind": "eqlm-grid"}
            )
        )
    else:
        eid = str(exp.experiment_id)
    data = spec.model_dump()
    pre_ids = {
        int(r.data.tags["lander.pretrain"]): r.info.run_id
        for r in _finished(client, eid, "pretrain")
    }
    missing = [p for p in range(spec.pretrain.runs) if p not in pre_ids]
    if missing:
        pre_ids.update(_pretrain(data, missing, tracking_uri, eid, spec, progress))
    init_ids: dict[tuple[int, int], str] = {}
    for r in client.search_runs([eid], "tags.`lander.kind` = 'init'", max_results=50_000):
        init_ids[(int(r.data.tags["lander.pretrain"]), int(r.data.tags["lander.init"]))] = (
            r.info.run_id
        )
    for p in range(spec.pretrain.runs):
        for i in range(spec.inits):
            if (p, i) not in init_ids:
                run = client.create_run(
                    eid,
                    run_name=f"init-{p}-{i}",
                    tags={
                        "lander.kind": "init",
                        "lander.pretrain": str(p),
                        "lander.init": str(i),
                        "mlflow.parentRunId": pre_ids[p],
                    },
                )
                client.set_terminated(run.info.run_id, "FINISHED")
                init_ids[(p, i)] = run.info.run_id
    done = {
        (
            int(r.data.tags["lander.pretrain"]),
            int(r.data.tags["lander.init"]),
            int(r.data.tags["lander.seed"]),
        )
        for r in _finished(client, eid, "cell")
    }
    remote_cells = ray.remote(num_cpus=spec.threads_per_task, max_retries=0)(cells_task)
    refs = []
    wanted = {
        (p, i, s)
        for p in range(spec.pretrain.runs)
        for i in range(spec.inits)
        for s in range(spec.seeds)
    }
    if refine is not None:
        wanted |= {(*refine, s) for s in range(spec.seeds, spec.seeds + extra_seeds)}
    for p in range(spec.pretrain.runs):
        todo = [
            (i, s, init_ids[(p, i)])
            for (pp, i, s) in sorted(wanted)
            if pp == p and (p, i, s) not in done
        ]
        for start in range(0, len(todo), spec.cells_per_task):
            refs.append(
                remote_cells.remote(
                    data,
                    p,
                    pre_ids[p],
                    todo[start : start + spec.cells_per_task],
                    tracking_uri,
                    eid,
                )
            )
    ran = 0
    if progress is not None:
        progress("cells", len(done & wanted), len(wanted))
    while refs:
        ready, refs = ray.wait(refs, num_returns=1)
        ran += int(ray.get(ready[0]))
        if progress is not None:
            progress("cells", len(done & wanted) + ran, len(wanted))
    total = len(_finished(client, eid, "cell"))
    return {
        "experiment_id": eid,
        "cells_run": ran,
        "cells_finished": total,
        "pretrain_runs": len(pre_ids),
        "tracking_uri": tracking_uri,
    }


__all__ = [
    "EpisodeCounter",
    "GridSpec",
    "check_refine",
    "load_grid_spec",
    "parse_grid_spec",
    "run_grid",
]
