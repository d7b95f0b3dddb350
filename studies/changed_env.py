"""The changed-environment study (§6.3.4, Figure 6.7, Tables 6.5, 6.7, 6.8).

For one agent of the grid (a pretraining run and an initialisation), EQLM trains online in
the ``changed`` scenario (Table 6.6: new initial state, N(-500, 100 N) disturbances) for
N_ep = 2^i episodes, then flies test episodes with online updates; the same agents with
no online training give the offline-updated baseline. With ``terminal_descent`` the
optimiser flies the last 10 m of every test episode, and the full open-loop optimal
trajectories give the comparison of Tables 6.5 and 6.8.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd
from mlflow.tracking import MlflowClient

from lander.config import SCENARIOS
from studies.eqlm_grid import SUMMARY_KEYS, GridSpec, build_agents, summarise
from studies.errors import StudyError
from studies.stores import mask_url, open_tracking


def changed_env_study(
    grid: GridSpec,
    tracking_uri: str,
    pretrain: int,
    init: int,
    exponents: range = range(1, 9),
    seeds: int = 10,
    test_episodes: int = 500,
    terminal_descent: bool = False,
) -> pd.DataFrame:
    """Rows (mode, n_ep, seed, summary statistics); mode ``offline``, ``online`` and, with
    the terminal descent, ``open_loop`` (the full optimal trajectories).

    Only reads the grid's store (opened with ``create=False``): a missing store or grid
    is a one-line :class:`StudyError` before any training.
    """
    from agents.eqlm_agent import run_online

    client: MlflowClient = open_tracking(tracking_uri, create=False)
    exp = client.get_experiment_by_name(grid.name)
    if exp is None:
        raise StudyError(
            f"no grid experiment {grid.name!r} in {mask_url(tracking_uri)}: run the grid first"
        )
    found = [
        r
        for r in client.search_runs(
            [exp.experiment_id],
            f"tags.`lander.kind` = 'pretrain' and tags.`lander.pretrain` = '{pretrain}'",
        )
        if r.info.status == "FINISHED"
    ]
    if not found:
        raise StudyError(f"grid {grid.name!r} has no finished pretraining run {pretrain}")
    run_id = found[0].info.run_id
    changed = dict(SCENARIOS["changed"])
    if terminal_descent:
        changed["handover_altitude_m"] = 10.0
    cells = [(init, 10_000 + s) for s in range(seeds)]  # update seeds apart from the grid's
    rows: list[dict[str, Any]] = []
    env_seeds = [20_000_000 + s for s in range(seeds)]
    offline, env = build_agents(grid, client, pretrain, run_id, cells, changed)
    test = run_online(
        offline, env, test_episodes, env_seeds, learn=False, terminal_descent=terminal_descent
    )
    for agent, g in test.groupby("agent"):
        rows.append({"mode": "offline", "n_ep": 0, "seed": int(str(agent)), **summarise(g)})
    for i in exponents:
        n_ep = 2**i
        agents, env = build_agents(grid, client, pretrain, run_id, cells, changed)
        run_online(agents, env, n_ep, [x + i for x in env_seeds])
        test = run_online(
            agents, env, test_episodes, env_seeds, learn=True, terminal_descent=terminal_descent
        )
        for agent, g in test.groupby("agent"):
            rows.append({"mode": "online", "n_ep": n_ep, "seed": int(str(agent)), **summarise(g)})
    if terminal_descent:
        from lander.guidance.terminal import open_loop_baseline

        base = open_loop_baseline(test_episodes, env.replace(handover_altitude_m=None), seed=0)
        rows.append(
            {
                "mode": "open_loop",
                "n_ep": 0,
                "seed": 0,
                **summarise(
                    base[base["status"] == "optimal"].assign(
                        success=lambda f: f["success"].astype(float)
                    )
                ),
            }
        )
    return pd.DataFrame(rows)


def plot_figure_6_7(frame: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    online = frame[frame["mode"] == "online"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    labels = {
        "xy_position_m": "xy-position (m)",
        "xy_velocity_mps": "xy-velocity (m/s)",
        "z_velocity_mps": "z-velocity (m/s)",
        "fuel_kg": "fuel (kg)",
    }
    for ax, key in zip(axes.flat, SUMMARY_KEYS, strict=True):
        stats = online.groupby("n_ep")[f"mean_{key}"].agg(["mean", "std"]).fillna(0.0)
        ax.plot(stats.index, stats["mean"], marker="o")
        ax.fill_between(
            stats.index, stats["mean"] - stats["std"], stats["mean"] + stats["std"], alpha=0.25
        )
        off = frame[frame["mode"] == "offline"][f"mean_{key}"].mean()
        ax.axhline(off, color="0.4", ls="--", label="no online training")
        ax.set_xscale("log", base=2)
        ax.set_ylabel(f"mean terminal {labels[key]}")
        ax.legend(fontsize=8)
    for ax in axes[-1]:
        ax.set_xlabel("online training episodes N_ep")
    fig.suptitle("Changed environment: online EQLM training (mean +/- std over seeds)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def table_6_7(frame: pd.DataFrame) -> pd.DataFrame:
    """Mean over seeds per mode (and N_ep for the online rows)."""
    cols = [c for c in frame.columns if c.startswith(("mean_", "max_")) or c == "success_rate"]
    return frame.groupby(["mode", "n_ep"])[cols].mean().reset_index()


__all__ = ["changed_env_study", "plot_figure_6_7", "table_6_7"]
