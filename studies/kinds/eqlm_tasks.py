"""The EQLM grid's units of work: pretraining runs, and batches of cells.

Plain functions the engine runs as Ray tasks. :func:`pretrain_task` trains the missing
pretraining runs (DQN with demonstrations) as one batch, streaming the episodes finished
so far to the driver, and stores each run with its networks and a sample of its replay
memory (``pretrained.pt``). :func:`cells_task` builds EQLM agents for cells of one
pretraining run, trains them online, tests them with online updates, and records each
cell's summary on its own run. Every seed comes from the driver (see
:mod:`studies.kinds.eqlm_seeds`).
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Generator
from pathlib import Path
from typing import Any

from mlflow.entities import Metric
from mlflow.tracking import MlflowClient

from lander.vocabulary import (
    EPISODE_RETURN,
    PRETRAINED_FILE,
    RUN_CELL,
    RUN_PRETRAIN,
    SCHEME,
    TAG_FAIL_REASON,
    TAG_INIT,
    TAG_KIND,
    TAG_PARENT,
    TAG_PRETRAIN,
    TAG_PRETRAIN_RUN,
    TAG_SEED,
    TEST_PREFIX,
    THESIS_DEFINITIONS_SCHEME,
)
from studies.eqlm_grid import GridSpec, summarise
from studies.kinds.eqlm_seeds import AgentSeeds
from studies.run_context import run_tags

#: Steps between two episode counts the pretraining task reports.
REPORT_EVERY_STEPS = 200
#: Transitions of each pretraining run's replay memory kept in its artifact.
REPLAY_SAMPLE = 20_000


def pretrain_task(
    spec: dict[str, Any], runs: list[int], tracking_uri: str, experiment_id: str
) -> Generator[int, None, dict[int, str]]:
    """Train pretraining runs ``runs`` as one batch; one MLflow run each.

    Yields the episodes finished so far, summed over the runs, while they train; returns
    each run's MLflow run id.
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
    config = get_preset(p.preset, **p.overrides)  # k_demo > 0 has demos (EQLMGrid.check)
    trainer = DQNTrainer(config, env, runs, p.episodes, demos)
    while not trainer.run(max_steps=REPORT_EVERY_STEPS):
        yield sum(min(n, p.episodes) for n in trainer.episode_count)
    yield sum(min(n, p.episodes) for n in trainer.episode_count)
    result = trainer.result()
    client = MlflowClient(tracking_uri)
    ids = {}
    for i, run_index in enumerate(runs):
        run = client.create_run(
            experiment_id,
            run_name=f"pretrain-{run_index}",
            tags={
                **run_tags(),
                TAG_KIND: RUN_PRETRAIN,
                TAG_PRETRAIN: str(run_index),
            },
        )
        curve = result.episodes[result.episodes.seed == run_index]
        ts = int(time.time() * 1000)
        metrics = [
            Metric(EPISODE_RETURN, float(r), ts, int(e))
            for e, r in zip(curve["episode"], curve["return"], strict=True)
        ]
        client.log_batch(run.info.run_id, metrics=metrics)  # MLflow splits it into calls
        take = min(trainer.memory.size, REPLAY_SAMPLE)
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
            path = Path(tmp) / PRETRAINED_FILE
            torch.save(state, path)
            client.log_artifact(run.info.run_id, str(path))
        client.set_terminated(run.info.run_id, "FINISHED")
        ids[run_index] = run.info.run_id
    return ids


def load_pretrained(client: MlflowClient, pretrain_run_id: str) -> dict[str, Any]:
    """The ``pretrained.pt`` state of a stored pretraining run."""
    import torch

    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(pretrain_run_id, PRETRAINED_FILE, tmp)
        return dict(torch.load(path, weights_only=True))


def build_agents(
    g: GridSpec,
    client: MlflowClient,
    pretrain_run_id: str,
    replay_seed: int,
    seeds: list[AgentSeeds],
    env_overrides: dict[str, Any] | None = None,
    scheme: int = SCHEME,
) -> tuple[Any, Any]:
    """EQLM agents (one per entry of ``seeds``) of one stored pretraining run, and their
    env; ``replay_seed`` seeds the random-policy replay memory. Under the grid's
    ``scheme`` from :data:`~lander.vocabulary.THESIS_DEFINITIONS_SCHEME` the online updates
    draw their ``k_agent`` samples from the agent's memory and the demonstrations together
    (§6.3.2); earlier grids drew them from the agent's memory alone."""
    from agents.eqlm_agent import EQLMAgents, EQLMConfig, Memory, combined_memory, random_memory
    from lander.config import stored_env

    state = load_pretrained(client, pretrain_run_id)
    env = stored_env(state["env"])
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
        max(3 * g.eqlm.n_init, 2000), seed=replay_seed, observation=env.observation
    )
    demo_mem = agent_mem
    if g.pretrain.demos:
        from lander.demo_file import load_demonstrations

        d = load_demonstrations(g.pretrain.demos)
        demo_mem = Memory(d.obs, d.action, d.reward, d.next_obs, d.terminated.astype(float))
    n = len(seeds)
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
    combined = scheme >= THESIS_DEFINITIONS_SCHEME and demo_mem is not agent_mem
    agents = EQLMAgents.from_pretrained(
        params,
        target,
        config,
        agent_mem,
        rand_mem,
        demo_mem,
        init_seeds=[s.init for s in seeds],
        update_seeds=[s.update for s in seeds],
        update_memory=combined_memory(agent_mem, demo_mem) if combined else None,
    )
    return agents, env


def cells_task(
    spec: dict[str, Any],
    pretrain: int,
    pretrain_run_id: str,
    replay_seed: int,
    cells: list[tuple[int, int, str, AgentSeeds]],
    tracking_uri: str,
    experiment_id: str,
    scheme: int = SCHEME,
) -> int:
    """Run the EQLM cells (init, seed, init_run_id, seeds) of one pretraining run as one
    batch, under the experiment's ``scheme``; returns how many were recorded."""
    import torch

    from agents.eqlm_agent import run_online

    g = GridSpec.model_validate(spec)
    torch.set_num_threads(g.threads_per_task)
    client = MlflowClient(tracking_uri)
    seeds = [s for *_, s in cells]
    agents, env = build_agents(g, client, pretrain_run_id, replay_seed, seeds, scheme=scheme)
    run_online(agents, env, g.eqlm_episodes, [s.train_env for s in seeds], scheme=scheme)
    test = run_online(agents, env, g.test_episodes, [s.test_env for s in seeds], scheme=scheme)
    ts = int(time.time() * 1000)
    for agent, (init, seed, init_run, _) in enumerate(cells):
        frame = test[test.agent == agent]
        metrics = [Metric(f"{TEST_PREFIX}{k}", v, ts, 0) for k, v in summarise(frame).items()]
        failed = agent in agents.failed
        run = client.create_run(
            experiment_id,
            run_name=f"cell-{pretrain}-{init}-{seed}",
            tags={
                **run_tags(),
                TAG_KIND: RUN_CELL,
                TAG_PRETRAIN: str(pretrain),
                TAG_INIT: str(init),
                TAG_SEED: str(seed),
                TAG_PARENT: init_run,
                TAG_PRETRAIN_RUN: pretrain_run_id,
            },
        )
        client.log_batch(run.info.run_id, metrics=metrics)
        if failed:
            client.set_tag(run.info.run_id, TAG_FAIL_REASON, agents.failed[agent])
        client.set_terminated(run.info.run_id, "FAILED" if failed else "FINISHED")
    return len(cells)


__all__ = ["build_agents", "cells_task", "load_pretrained", "pretrain_task"]
