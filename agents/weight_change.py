"""How far the output layer moves: EQLM against RMSprop on the same data (Figure 6.10).

For each run, a 300-200-300 Q-network (Glorot-initialised; the frozen copy is its target)
gets a regularised EQLM initialisation from 3000 random-policy transitions; then the same
100 minibatches of 40 transitions update beta by EQLM and, separately, by RMSprop on the
squared TD error of the output layer at each learning rate. The norm ||beta_t - beta_0||
is recorded after every step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import torch

from agents.eqlm import eqlm_update, init_regularised
from agents.eqlm_agent import EQLMAgents, EQLMConfig, random_memory, split_network
from agents.qnet import init_params
from lander.config import make_config


def weight_change_study(
    runs: int = 8,
    steps: int = 100,
    lrs: tuple[float, ...] = (1e-5, 1e-4),
    seed: int = 0,
    hidden: tuple[int, ...] = (300, 200, 300),
) -> pd.DataFrame:
    """Rows (run, step, method, norm) with method ``eqlm`` or ``rmsprop_lr=<lr>``."""
    torch.set_num_threads(1)
    env = make_config("disturbed", observation="raw")
    rows = []
    for run in range(runs):
        rng = np.random.default_rng([seed, run])
        memory = random_memory(3000 + steps * 40, seed * 1000 + run)
        params = init_params([env.obs_dim, *hidden, 27], [rng])
        target = [p.clone() for p in params]
        agents = EQLMAgents(
            split_network(params)[0],
            target,
            split_network(params)[1],
            np.zeros(0),
            EQLMConfig(),
            memory,
            memory,
            [rng],
        )
        H0, T0 = agents.targets_for(memory.take(np.arange(3000)), agent=0)
        P, beta0 = init_regularised(H0, T0)
        beta = beta0.copy()
        batches = [memory.take(np.arange(3000 + 40 * t, 3040 + 40 * t)) for t in range(steps)]
        agents.beta = beta0[None].copy()
        for t, batch in enumerate(batches, start=1):
            H, T = agents.targets_for(batch, agent=0)
            P, beta = eqlm_update(P, beta, H, T)
            rows.append(
                {
                    "run": run,
                    "step": t,
                    "method": "eqlm",
                    "norm": float(np.linalg.norm(beta - beta0)),
                }
            )
        for lr in lrs:
            b = torch.tensor(beta0, requires_grad=True)
            opt = torch.optim.RMSprop([b], lr=lr, alpha=0.9, eps=1e-7)
            for t, batch in enumerate(batches, start=1):
                agents.beta = b.detach().numpy()[None].copy()
                H, T = agents.targets_for(batch, agent=0)
                Ht, Tt = torch.from_numpy(H), torch.from_numpy(T)
                loss = ((Ht @ b - Tt) ** 2).sum(dim=1).mean()  # only T[a] differs from Q
                opt.zero_grad()
                loss.backward()
                opt.step()
                rows.append(
                    {
                        "run": run,
                        "step": t,
                        "method": f"rmsprop_lr={lr:g}",
                        "norm": float(torch.linalg.norm(b.detach() - torch.from_numpy(beta0))),
                    }
                )
    return pd.DataFrame(rows)


def plot_weight_change(frame: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for method, group in frame.groupby("method"):
        stats = group.groupby("step")["norm"].agg(["mean", "std"])
        ax.plot(stats.index, stats["mean"], label=str(method))
        ax.fill_between(
            stats.index, stats["mean"] - stats["std"], stats["mean"] + stats["std"], alpha=0.2
        )
    ax.set_yscale("log")
    ax.set_xlabel("update step")
    ax.set_ylabel("||beta_t - beta_0|| (log scale)")
    ax.set_title(f"Output-layer change, mean +/- std over {frame['run'].nunique()} runs")
    ax.legend()
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


__all__ = ["plot_weight_change", "weight_change_study"]
