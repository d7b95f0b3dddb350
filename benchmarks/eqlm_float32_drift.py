"""Drift of a float32 P against float64 over whole EQLM grid cells (beta, Pareto objectives).

    python benchmarks/eqlm_float32_drift.py [--quick] [--json FILE]

Cells are those of the chapter-6 grid (studies/specs/eqlm-grid.toml: the Table 6.1
network, disturbed scenario, raw state, the spec's EQLM settings and seeds, each cell
flying the spec's 500 training and 500 test episodes with online updates): P pretraining
runs x I initialisations x S update seeds. The pretraining is DQN with the ``pretraining``
set for a few dozen episodes, without demonstrations (the demonstration memory is the
replay memory, as the grid does without a demonstration file): what is measured is the
arithmetic's drift, which needs every update of a cell, not a good pilot.

Every agent flies with the same seeds in float64 (the reference) and with a float32 P;
the agents of the first ``--control-runs`` pretraining runs also fly a control, float64
from a P0 rounded once to float32, which shows how far a greedy policy drifts from a
single rounding alone. ``--processes`` flies that many batches at once.

Per Pareto objective (the six of ``studies.pareto.DEFAULT_OBJECTIVES``, each a cell's
summary of its test episodes) it reports the seed-to-seed spread (the standard deviation
over a cell's seeds in float64, pooled over cells), and the move (float32 minus float64,
same agent) as its RMS, largest and mean over agents, each divided by the spread.
float32 qualifies as the default only if every objective's RMS move is under a tenth of
its spread. beta's drift is ||beta_32 - beta_64|| / ||beta_64|| per agent, against the
same ratio between two seeds of a cell. ``--quick`` (one cell of 3 seeds, 2 + 2
episodes, about a minute) checks that it runs.
"""

from __future__ import annotations

import itertools
import multiprocessing
import pickle
import statistics
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch
from _common import machine, parser, write_json

from agents.config import get_preset
from agents.dqn import DQNTrainer
from agents.eqlm_agent import EQLMAgents, EQLMConfig, Memory, random_memory, run_online
from lander.config import make_config
from lander.vocabulary import SCHEME
from studies.eqlm_grid import load_grid_spec, summarise
from studies.kinds.eqlm_seeds import GridSeeds
from studies.pareto import DEFAULT_OBJECTIVES

SPEC = Path(__file__).resolve().parents[1] / "studies" / "specs" / "eqlm-grid.toml"
ARMS = ("float64", "float32", "control")
#: Terminal columns that say whether two flights of an episode were the same flight.
SAME_FLIGHT = ("episode_steps", "xy_position_m", "z_velocity_mps", "fuel_kg")


def pretrain(runs: int, episodes: int) -> list[dict[str, Any]]:
    """Networks and replay memory of ``runs`` short pretraining runs (one batch)."""
    env = make_config("disturbed", observation="raw")
    trainer = DQNTrainer(get_preset("pretraining", k_demo=0), env, list(range(runs)), episodes)
    trainer.run()
    result, size = trainer.result(), trainer.memory.size
    mem = trainer.memory
    return [
        {
            "params": [t[i].detach().clone() for t in result.params],
            "target": [t[i].detach().clone() for t in trainer.target],
            "memory": Memory(
                mem.obs[i, :size].numpy(),
                mem.action[i, :size].numpy(),
                mem.reward[i, :size].double().numpy(),
                mem.next_obs[i, :size].numpy(),
                mem.done[i, :size].double().numpy(),
            ),
        }
        for i in range(runs)
    ]


def fly(
    net: dict[str, Any], pretrain_run: int, cells: list[tuple[int, int]], arm: str, n_ep: int
) -> dict[str, Any]:
    """The agents (init, seed) of one pretraining run as one batch, in ``arm``: their
    training and test episodes, beta after training and at the end, the failed agents."""
    torch.set_num_threads(1)
    t0 = time.perf_counter()
    g = load_grid_spec(SPEC)
    seeds = [GridSeeds(SCHEME).cell(pretrain_run, i, s) for i, s in cells]
    e = g.eqlm
    config = EQLMConfig(
        n_step=e.n_step,
        k_agent=e.k_agent,
        k_random=e.k_random,
        gamma=0.926,
        init=e.init,
        gamma_bar=e.gamma_bar,
        n_init=e.n_init,
        precision="float32" if arm == "float32" else "float64",
    )
    rand = random_memory(
        max(3 * e.n_init, 2000), GridSeeds(SCHEME).replay_sample(pretrain_run), "raw"
    )
    n = len(cells)
    agents = EQLMAgents.from_pretrained(
        [p[None].repeat(n, *([1] * p.dim())) for p in net["params"]],
        [p[None].repeat(n, *([1] * p.dim())) for p in net["target"]],
        config,
        net["memory"],
        rand,
        net["memory"],
        init_seeds=[s.init for s in seeds],
        update_seeds=[s.update for s in seeds],
    )
    if arm == "control":
        agents.P = np.ascontiguousarray(agents.P.astype(np.float32).astype(np.float64))
    env = make_config("disturbed", observation="raw")
    train = run_online(agents, env, n_ep, [s.train_env for s in seeds])
    trained = np.array(agents.beta, copy=True)
    test = run_online(agents, env, n_ep, [s.test_env for s in seeds])
    print(f"pretrain run {pretrain_run}, {arm}: {time.perf_counter() - t0:.0f} s", flush=True)
    return {
        "train": train,
        "test": test,
        "trained": trained,
        "final": np.array(agents.beta, copy=True),
        "failed": set(agents.failed),
        "seconds": time.perf_counter() - t0,
        "steps": int(train["episode_steps"].sum() + test["episode_steps"].sum()),
    }


def cached(folder: Path | None, name: str, make: Callable[[], Any]) -> Any:
    """``make()``, kept in ``folder/name.pkl`` when a folder is given (and read back)."""
    path = None if folder is None else folder / f"{name}.pkl"
    if path is not None and path.exists():
        return pickle.loads(path.read_bytes())
    value = make()
    if path is not None:
        path.write_bytes(pickle.dumps(value))
    return value


def fly_cached(folder: Path | None, net: dict[str, Any], run: int, *args: Any) -> dict[str, Any]:
    return cached(folder, f"fly-{run}-{args[1]}", lambda: fly(net, run, *args))


def first_difference(a: pd.DataFrame, b: pd.DataFrame) -> int:
    """The first episode (1-based) whose flight differs between two frames of one agent;
    one past the last if none does."""
    same = (a[list(SAME_FLIGHT)].to_numpy() == b[list(SAME_FLIGHT)].to_numpy()).all(axis=1)
    return int(np.argmin(same)) + 1 if not same.all() else len(same) + 1


def rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


def analyse(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The drift summary of per-agent rows (see the module docstring)."""
    frame = pd.DataFrame(rows)
    out: dict[str, Any] = {"objectives": {}}
    groups = frame.groupby(["pretrain", "init"])
    for obj in DEFAULT_OBJECTIVES:
        ref = frame[f"float64/{obj}"]
        spread = float(np.sqrt(groups[f"float64/{obj}"].var(ddof=1).mean()))
        entry: dict[str, float] = {"spread": spread, "float64_mean": float(ref.mean())}
        for arm in ("float32", "control"):
            move = (frame[f"{arm}/{obj}"] - ref).dropna()  # the control flies some runs only
            entry[f"{arm}_rms_move_over_spread"] = float(np.sqrt((move**2).mean()) / spread)
            entry[f"{arm}_max_move_over_spread"] = float(move.abs().max() / spread)
            entry[f"{arm}_mean_move_over_spread"] = float(move.mean() / spread)
        out["objectives"][obj] = entry
    for arm in ("float32", "control"):
        for when in ("trained", "final"):
            out[f"beta_{when}_rel_drift_{arm}_median"] = float(
                frame[f"{arm}/beta_{when}_rel"].median()
            )
        out[f"first_different_train_episode_{arm}_median"] = float(
            frame[f"{arm}/first_difference"].median()
        )
        out[f"first_different_train_episode_{arm}_min"] = int(
            frame[f"{arm}/first_difference"].min()
        )
    out["beta_final_rel_seed_to_seed_median"] = float(
        statistics.median(r["seed_to_seed_beta_rel"] for r in rows if "seed_to_seed_beta_rel" in r)
    )
    out["qualifies"] = all(
        e["float32_rms_move_over_spread"] < 0.1 for e in out["objectives"].values()
    )
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    p.add_argument("--pretrain-runs", type=int, default=2)
    p.add_argument("--inits", type=int, default=4)
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--pretrain-episodes", type=int, default=50)
    p.add_argument(
        "--control-runs", type=int, default=1, help="pretraining runs that fly the control"
    )
    p.add_argument("--processes", type=int, default=1, help="batches flown at once")
    p.add_argument("--cache", type=Path, default=None, help="keep finished batches here")
    p.add_argument("--episodes", type=int, default=None, help="default: the grid spec's")
    args = p.parse_args()
    torch.set_num_threads(1)
    g = load_grid_spec(SPEC)
    if args.quick:
        args.pretrain_runs, args.inits, args.pretrain_episodes = 1, 1, 3
        args.episodes = args.episodes or 2
    assert g.eqlm_episodes == g.test_episodes
    n_ep = args.episodes or g.eqlm_episodes
    results: dict[str, Any] = {
        "machine": machine(),
        "pretrain_runs": args.pretrain_runs,
        "inits": args.inits,
        "seeds": args.seeds,
        "pretrain_episodes": args.pretrain_episodes,
        "episodes": n_ep,
        "control_runs": args.control_runs,
        "seconds": dict.fromkeys(ARMS, 0.0),
        "agent_steps": dict.fromkeys(ARMS, 0),
    }
    cache = None
    if args.cache is not None:  # one folder per setting: a rerun resumes where it stopped
        cache = args.cache / (
            f"p{args.pretrain_runs}-pe{args.pretrain_episodes}-i{args.inits}-s{args.seeds}-e{n_ep}"
        )
        cache.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    nets = cached(cache, "pretrained", lambda: pretrain(args.pretrain_runs, args.pretrain_episodes))
    results["pretrain_seconds"] = time.perf_counter() - t0
    print(f"pretraining: {results['pretrain_seconds']:.0f} s", flush=True)
    cells = list(itertools.product(range(args.inits), range(args.seeds)))
    jobs = [
        (run, arm)
        for arm in ("float64", "control", "float32")
        for run in range(args.pretrain_runs)
        if arm != "control" or run < args.control_runs
    ]
    with multiprocessing.get_context("spawn").Pool(args.processes) as pool:
        done = pool.starmap(
            fly_cached, [(cache, nets[run], run, cells, arm, n_ep) for run, arm in jobs]
        )
    flown = dict(zip(jobs, done, strict=True))
    rows: list[dict[str, Any]] = []
    for (_, arm), f in flown.items():
        results["seconds"][arm] += f["seconds"]
        results["agent_steps"][arm] += f["steps"]
    for run in range(args.pretrain_runs):
        ref = flown[run, "float64"]
        for a, (init, seed) in enumerate(cells):
            row: dict[str, Any] = {"pretrain": run, "init": init, "seed": seed}
            for arm in ARMS:
                if (run, arm) not in flown:
                    continue
                f = flown[run, arm]
                test, train = f["test"], f["train"]
                row.update({f"{arm}/{k}": v for k, v in summarise(test[test.agent == a]).items()})
                row[f"{arm}/failed"] = a in f["failed"]
                if arm != "float64":
                    row[f"{arm}/beta_trained_rel"] = rel(f["trained"][a], ref["trained"][a])
                    row[f"{arm}/beta_final_rel"] = rel(f["final"][a], ref["final"][a])
                    row[f"{arm}/first_difference"] = first_difference(
                        train[train.agent == a], ref["train"][ref["train"].agent == a]
                    )
            if seed > 0:  # against the cell's previous seed, float64
                row["seed_to_seed_beta_rel"] = rel(ref["final"][a], ref["final"][a - 1])
            rows.append(row)
    results.update(analyse(rows))
    results["failed"] = {arm: sum(bool(r.get(f"{arm}/failed")) for r in rows) for arm in ARMS}
    results["float32_vs_float64_agent_steps_per_s"] = (
        results["agent_steps"]["float32"] / results["seconds"]["float32"]
    ) / (results["agent_steps"]["float64"] / results["seconds"]["float64"])
    if args.json is not None:
        pd.DataFrame(rows).to_csv(args.json.with_suffix(".agents.csv"), index=False)
    write_json(args.json, results)


if __name__ == "__main__":
    main()
