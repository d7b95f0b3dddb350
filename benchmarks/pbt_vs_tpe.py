"""PBT against TPE at equal env steps on a reduced chapter-4 problem, held-out losses.

    python benchmarks/pbt_vs_tpe.py [--quick] [--json FILE] [--root DIR [--resume]]
                                    [--scheduler pbt|pb2]

The problem is studies/specs/ch4-shaped-reward.toml made smaller: the reward-optimised
preset in the shaped state at 11 kN, the reward loss (minus the mean return of the last
500 episodes, here all of them), a study's value the upper end of the 95% BCa bootstrap CI
over seeds. Both searches get the six hyperparameters of its search space that a running
trainer can take (lr, target_sync_steps, eps_start, eps_decay_episodes, gamma,
batch_size), with the chapter's ranges; the layer sizes stay the preset's (a population
cannot change them mid-run). Sizes:

    full:    8 TPE trials (3 random start-up) vs a population of 8, each 4 seeds x 200
             episodes, PBT perturbing every 25 episodes; study seeds 0, 1, 2; held-out
             seeds 1000-1003
    --quick: 3 trials vs a population of 3, each 2 seeds x 12 episodes, every 4 episodes;
             study seed 0; held-out seeds 1000-1001 (checks the mechanism; 12 episodes is
             too short for the agents to learn much)

Equal env steps: the same number of trials as members, the same seeds and episodes, so the
same number of seed-episodes; the env steps each actually took (the sum of every tuning
seed run's ``episode_steps`` history in MLflow) are reported beside it, since episodes
differ in length. Each study runs through the engine as ``lander sweep`` runs it, in its
own stores under --root; each finished run leaves ``ROOT/<study>/run.json``, and
``--resume`` on the same --root keeps those runs and redoes the others from a clean folder,
so the full run (hours) goes on across killed sessions.

The winner of each study is scored on held-out seeds with the study's loss. TPE's best
trial is trained again through the APIs of ``lander validate STUDY --top-k 1 --seeds A-B``.
PBT's best member is a schedule, not a configuration: ``lander validate`` trains stored
Optuna trials' constant parameters, so this script replays the member's schedule itself
(:func:`studies.pbt_member.replay_schedule`: the same switches at the same episode counts,
on the fresh seeds in one batched trainer) and scores it with
:func:`studies.validation.heldout_loss`. The study seeds are the repeats (--repeats is not
used); ``heldout_loss_*`` are medians over them and ``winner`` the method with the lower
median held-out loss.
"""

from __future__ import annotations

import json
import os
import shutil
import statistics
import tempfile
import time
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from _common import (
    add_root_options,
    check_root,
    machine,
    parser,
    resumed_or_run,
    start_local_ray,
    write_json,
)

from lander.vocabulary import EPISODE_PREFIX, RUN_SEED, SCHEDULE_FILE, TAG_KIND, TAG_VALIDATION
from studies.kind import Progress
from studies.spec import StudySpec, parse_spec, read_toml

BASE_SPEC = Path(__file__).resolve().parent.parent / "studies" / "specs" / "ch4-shaped-reward.toml"
PERTURBED = ("lr", "target_sync_steps", "eps_start", "eps_decay_episodes", "gamma", "batch_size")
STEPS_METRIC = f"{EPISODE_PREFIX}steps"


@dataclass(frozen=True)
class Size:
    trials: int
    seeds: int
    episodes: int
    interval: int
    startup_trials: int
    heldout: tuple[int, ...]
    study_seeds: tuple[int, ...]


FULL = Size(8, 4, 200, 25, 3, tuple(range(1000, 1004)), (0, 1, 2))
QUICK = Size(3, 2, 12, 4, 2, (1000, 1001), (0,))


def make_spec(size: Size, method: str, seed: int, scheduler: str = "pbt") -> StudySpec:
    """The reduced ch4-shaped-reward spec as a TPE study or a population."""
    data = read_toml(BASE_SPEC)
    space = {k: v for k, v in data["search_space"].items() if k in PERTURBED}
    data.update(
        name=f"pbt-vs-tpe-{method}-s{seed}",
        kind=method,
        seeds=size.seeds,
        episodes=size.episodes,
        search_space=space,
        sampler={**data.get("sampler", {}), "seed": seed, "n_startup_trials": size.startup_trials},
        parallel={"trials_in_flight": 2, "seeds_per_task": size.seeds, "threads_per_task": 1},
    )
    if method == "pbt":
        data.pop("n_trials", None)
        data["pbt"] = {
            "scheduler": scheduler,
            "population": size.trials,
            "interval_episodes": size.interval,
        }
    else:
        data["n_trials"] = size.trials
    return parse_spec(data, f"{BASE_SPEC.name} (reduced, {method})")


class Printer:
    """Progress as one line per change of the engine's counts (the benchmark is logged)."""

    def __init__(self, name: str) -> None:
        self.name, self.t0, self.shown = name, time.perf_counter(), (-1, "")

    def __call__(self, p: Progress) -> None:
        if (p.done, p.phase) == self.shown:
            return
        self.shown = (p.done, p.phase)
        details = " ".join(f"{k}={v}" for k, v in p.details.items())
        elapsed = time.perf_counter() - self.t0
        print(f"[{self.name}] {p.phase} {p.done}/{p.total} ({elapsed:.0f} s) {details}", flush=True)


def env_steps(tracking_uri: str, study: str) -> int:
    """Env steps of every tuning seed run of ``study`` (validation runs left out)."""
    from mlflow.tracking import MlflowClient

    from studies.validation import search_all

    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(study)
    assert experiment is not None
    runs = search_all(client, experiment.experiment_id, f"tags.`{TAG_KIND}` = '{RUN_SEED}'")
    total = 0.0
    for run in runs:
        if TAG_VALIDATION not in run.data.tags:
            total += sum(m.value for m in client.get_metric_history(run.info.run_id, STEPS_METRIC))
    return int(total)


def run_tpe(size: Size, seed: int, root: Path) -> dict[str, Any]:
    """A TPE study, then its best trial on the held-out seeds (``lander validate``'s APIs)."""
    from studies.engine import (
        Engine,
        SweepOptions,
        default_storage,
        default_tracking_uri,
        run_sweep,
    )
    from studies.kinds.validation import ValidationKind
    from studies.validation import plan_validation

    spec = make_spec(size, "tpe", seed)
    folder = root / spec.name
    t0 = time.perf_counter()
    summary = run_sweep(spec, SweepOptions(root=folder), Printer(spec.name))
    wall = time.perf_counter() - t0
    storage, tracking = default_storage(folder), default_tracking_uri(folder)
    plan = plan_validation(spec.name, storage, tracking, top_k=1, seeds=size.heldout, spec=spec)
    engine = Engine(
        ValidationKind(plan), SweepOptions(storage=storage, tracking_uri=tracking, root=folder)
    )
    row = engine.run(Printer(f"{spec.name} validate")).table.rows[0]
    return {
        "method": "tpe",
        "study_seed": seed,
        "wall_s": wall,
        "env_steps": env_steps(tracking, spec.name),
        "best": f"trial {row.trial}",
        "best_params": summary.best_params,
        "tuning_loss": summary.best_value,
        "heldout_loss": row.heldout_loss,
        "heldout_ci": None if row.heldout_ci is None else list(row.heldout_ci),
    }


def run_pbt(size: Size, seed: int, root: Path, scheduler: str) -> dict[str, Any]:
    """A population, then its best member's schedule replayed on the held-out seeds."""
    import torch
    from mlflow.tracking import MlflowClient

    from studies.engine import Engine, SweepOptions, default_tracking_uri
    from studies.kinds.pbt import PBTKind
    from studies.pbt_member import replay_schedule, seed_losses
    from studies.validation import heldout_loss

    spec = make_spec(size, "pbt", seed, scheduler)
    folder = root / spec.name
    t0 = time.perf_counter()
    summary = Engine(PBTKind(spec), SweepOptions(root=folder)).run(Printer(spec.name))
    wall = time.perf_counter() - t0
    tracking = default_tracking_uri(folder)
    client = MlflowClient(tracking)
    best = client.search_runs(
        [summary.experiment_id],
        f"tags.`lander.kind` = 'trial' and tags.`lander.trial` = '{summary.best_member}'",
    )[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = client.download_artifacts(best.info.run_id, SCHEDULE_FILE, tmp)
        schedule = json.loads(Path(path).read_text())
    torch.set_num_threads(1)
    t1 = time.perf_counter()
    trainer = replay_schedule(spec, schedule, size.heldout)
    losses = seed_losses(trainer, spec.episodes, spec.loss, spec.loss_last_n)
    loss = heldout_loss(spec, int(summary.best_member or 0), losses)
    return {
        "method": f"{scheduler}",
        "study_seed": seed,
        "wall_s": wall,
        "env_steps": env_steps(tracking, spec.name),
        "best": f"member {summary.best_member} ({summary.best_lineage})",
        "best_params": summary.best_params,
        "schedule": schedule,
        "tuning_loss": summary.best_value,
        "heldout_loss": loss.value,
        "heldout_ci": [loss.ci_low, loss.ci_high],
        "replay_wall_s": time.perf_counter() - t1,
    }


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    add_root_options(p)
    p.add_argument(
        "--scheduler", choices=("pbt", "pb2"), default="pbt", help="the population's scheduler"
    )
    args = p.parse_args()
    check_root(p, args)
    size = QUICK if args.quick else FULL
    import ray

    t0 = time.perf_counter()
    cpus = os.cpu_count() or 1
    start_local_ray(cpus)
    root = (args.root or Path(tempfile.mkdtemp(prefix="pbt-bench-"))).resolve()
    runs = []
    try:
        for seed in size.study_seeds:
            tpe = root / make_spec(size, "tpe", seed).name
            runs.append(resumed_or_run(tpe, partial(run_tpe, size, seed, root)))
            pbt = root / make_spec(size, "pbt", seed, args.scheduler).name
            runs.append(resumed_or_run(pbt, partial(run_pbt, size, seed, root, args.scheduler)))
    finally:
        ray.shutdown()
        if args.root is None:
            shutil.rmtree(root, ignore_errors=True)
    out: dict[str, Any] = {}
    for method in ("tpe", args.scheduler):
        rs = [r for r in runs if r["method"] == method]
        out[f"heldout_loss_{method}"] = statistics.median(r["heldout_loss"] for r in rs)
        out[f"tuning_loss_{method}"] = statistics.median(r["tuning_loss"] for r in rs)
        out[f"env_steps_{method}"] = sum(r["env_steps"] for r in rs)
        out[f"wall_s_{method}"] = sum(r["wall_s"] for r in rs)
    out["env_steps_ratio_pbt_to_tpe"] = out[f"env_steps_{args.scheduler}"] / out["env_steps_tpe"]
    out["wall_ratio_pbt_to_tpe"] = out[f"wall_s_{args.scheduler}"] / out["wall_s_tpe"]
    lower = min(("tpe", args.scheduler), key=lambda m: out[f"heldout_loss_{m}"])
    write_json(
        args.json,
        {
            "machine": machine(),
            "quick": args.quick,
            "size": {
                "trials_or_members": size.trials,
                "seeds": size.seeds,
                "episodes": size.episodes,
                "interval_episodes": size.interval,
                "heldout_seeds": list(size.heldout),
                "study_seeds": list(size.study_seeds),
                "perturbed": list(PERTURBED),
            },
            "total_wall_s": time.perf_counter() - t0,
            **out,
            "winner": lower,
            "runs": runs,
        },
    )


if __name__ == "__main__":
    main()
