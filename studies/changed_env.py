"""The changed-environment study (§6.3.4, Figure 6.7, Tables 6.5, 6.7, 6.8).

For one agent of the grid (a pretraining run and an initialisation), EQLM trains online in
the ``changed`` scenario (Table 6.6: new initial state, N(-500, 100 N) disturbances) for
N_ep = 2^i episodes, then flies test episodes with online updates; the same agents with
no online training give the offline-updated baseline. With ``terminal_descent`` the
optimiser flies the last 10 m of every test episode, and the full open-loop optimal
trajectories give the comparison of Tables 6.5 and 6.8.

A study kind that only reads the grid's store: its units (the offline baseline, one per
N_ep, and the open-loop baseline) run as Ray tasks side by side, and their rows are put
together in that order. Its seeds follow the grid's scheme (:mod:`studies.kinds.eqlm_seeds`).
"""

from __future__ import annotations

from collections.abc import Hashable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pandas as pd
from mlflow.tracking import MlflowClient

from lander.config import SCENARIOS
from lander.vocabulary import (
    RUN_PRETRAIN,
    SUCCESS_RATE,
    TAG_KIND,
    TAG_PRETRAIN,
    TERMINAL_LABELS,
    TERMINAL_METRICS,
)
from studies.eqlm_grid import GridSpec, summarise
from studies.errors import StudyError
from studies.kind import Outcome, Unit, UnitKind
from studies.kinds.eqlm_seeds import GridSeeds
from studies.kinds.eqlm_tasks import build_agents, load_pretrained
from studies.stores import mask_url

if TYPE_CHECKING:
    from studies.engine.context import Context


def online_rows(
    grid: dict[str, Any],
    tracking_uri: str,
    run_id: str,
    replay_seed: int,
    seeds: list[Any],
    changed: dict[str, Any],
    n_ep: int,
    test_episodes: int,
    terminal_descent: bool,
    scheme: int,
) -> list[dict[str, Any]]:
    """Train fresh agents online for ``n_ep`` episodes (0: the offline baseline, tested
    without updates), test them; one row per agent. ``scheme`` is the grid's (the seeds of
    the terminal descent's landings follow it)."""
    from agents.eqlm_agent import run_online

    g = GridSpec.model_validate(grid)
    client = MlflowClient(tracking_uri)
    agents, env = build_agents(g, client, run_id, replay_seed, seeds, changed, scheme)
    if n_ep > 0:
        run_online(agents, env, n_ep, [s.train_env for s in seeds], scheme=scheme)
    test = run_online(
        agents,
        env,
        test_episodes,
        [s.test_env for s in seeds],
        learn=n_ep > 0,
        terminal_descent=terminal_descent,
        scheme=scheme,
    )
    mode = "online" if n_ep > 0 else "offline"
    return [
        {"mode": mode, "n_ep": n_ep, "seed": int(str(agent)), **summarise(frame)}
        for agent, frame in test.groupby("agent")
    ]


def open_loop_rows(
    tracking_uri: str, run_id: str, changed: dict[str, Any], test_episodes: int
) -> list[dict[str, Any]]:
    """The full open-loop optimal trajectories in the changed environment (one row)."""
    from lander.config import stored_env
    from lander.guidance.terminal import open_loop_baseline

    state = load_pretrained(MlflowClient(tracking_uri), run_id)
    env = stored_env(state["env"]).replace(**changed)
    base = open_loop_baseline(test_episodes, env.replace(handover_altitude_m=None), seed=0)
    optimal = base[base["status"] == "optimal"].assign(success=lambda f: f["success"].astype(float))
    return [{"mode": "open_loop", "n_ep": 0, "seed": 0, **summarise(optimal)}]


class ChangedEnvKind(UnitKind):
    """The changed-environment study of agent (``pretrain``, ``init``) of ``grid``."""

    tag = "changed-env"
    writes = False

    def __init__(
        self,
        grid: GridSpec,
        pretrain: int,
        init: int,
        exponents: range,
        seeds: int,
        test_episodes: int,
        terminal_descent: bool,
    ) -> None:
        self.grid = grid
        self.name = grid.name
        self.tracking_uri = grid.tracking_uri
        self.pretrain, self.init = pretrain, init
        self.exponents, self.n_seeds = exponents, seeds
        self.test_episodes, self.terminal_descent = test_episodes, terminal_descent
        self.launched = False
        self.rows: dict[Hashable, list[dict[str, Any]]] = {}
        self.order: list[Hashable] = []

    def open(self, ctx: Context) -> None:
        """Find the grid's pretraining run; a missing grid or run is a one-line error."""
        self.ctx = ctx
        exp = ctx.existing_experiment()
        if exp is None:
            raise StudyError(
                f"no grid experiment {self.name!r} in {mask_url(ctx.tracking_uri)}: "
                "run the grid first"
            )
        self.seeds = GridSeeds(exp.scheme)
        query = (
            f"tags.`{TAG_KIND}` = '{RUN_PRETRAIN}' and tags.`{TAG_PRETRAIN}` = '{self.pretrain}'"
        )
        found = [r for r in ctx.client.search_runs([exp.id], query) if r.info.status == "FINISHED"]
        if not found:
            raise StudyError(f"grid {self.name!r} has no finished pretraining run {self.pretrain}")
        self.run_id = found[0].info.run_id

    def next_units(self) -> list[Unit]:
        if self.launched:
            return []
        self.launched = True
        changed = dict(SCENARIOS["changed"])
        if self.terminal_descent:
            changed["handover_altitude_m"] = 10.0
        uri, p, i = self.ctx.tracking_uri, self.pretrain, self.init
        replay = self.seeds.replay_sample(p)
        grid = self.grid.model_dump()
        units = []
        for n_ep, exponent in [(0, 0), *((2**e, e) for e in self.exponents)]:
            seeds = [self.seeds.changed(p, i, s, exponent) for s in range(self.n_seeds)]
            args = (grid, uri, self.run_id, replay, seeds, changed, n_ep)
            units.append(
                Unit(
                    online_rows,
                    (*args, self.test_episodes, self.terminal_descent, self.seeds.scheme),
                    (n_ep,),
                )
            )
        if self.terminal_descent:
            loop_args = (uri, self.run_id, changed, self.test_episodes)
            units.append(Unit(open_loop_rows, loop_args, ("open_loop",)))
        self.order = [u.trials[0] for u in units]
        return units

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        if outcome.error is not None:
            raise outcome.error
        self.rows[unit.trials[0]] = outcome.value

    def summary(self) -> pd.DataFrame:
        """Rows (mode, n_ep, seed, summary statistics): ``offline``, ``online`` by N_ep and,
        with the terminal descent, ``open_loop``."""
        return pd.DataFrame([row for key in self.order for row in self.rows[key]])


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
    from studies.engine import Engine, SweepOptions

    kind = ChangedEnvKind(grid, pretrain, init, exponents, seeds, test_episodes, terminal_descent)
    frame: pd.DataFrame = Engine(kind, SweepOptions(tracking_uri=tracking_uri)).run()
    return frame


def plot_figure_6_7(frame: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    online = frame[frame["mode"] == "online"]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    labels = {k: f"{label} ({unit})" for k, (label, unit) in TERMINAL_LABELS.items()}
    for ax, key in zip(axes.flat, TERMINAL_METRICS, strict=True):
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
    cols = [c for c in frame.columns if c.startswith(("mean_", "max_")) or c == SUCCESS_RATE]
    return frame.groupby(["mode", "n_ep"])[cols].mean().reset_index()


__all__ = ["ChangedEnvKind", "changed_env_study", "plot_figure_6_7", "table_6_7"]
