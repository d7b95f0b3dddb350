"""Hyperband pruning against none on a reduced chapter-4 study: env steps, time, held-out loss.

    python benchmarks/pruning.py [--quick] [--json FILE] [--root DIR [--resume]] [--pruners P,...]

The study is studies/specs/ch4-shaped-reward.toml made smaller: TPE over the same nine DQN
hyperparameters and ranges, the reward-optimised preset for the rest, the shaped state at
11 kN, the reward loss (minus the mean return of the last 500 episodes, here all of them),
the trial scored by the upper end of its 95% BCa bootstrap CI over seeds. Its size:

    full:    12 trials x 4 seeds x 200 episodes, 6 random start-up trials, report_every = 20
             (sampler seeds 0, 1, 2; held-out seeds 1000-1003)
    --quick:  8 trials x 2 seeds x  20 episodes, 4 random start-up trials, report_every = 4
             (sampler seed 0; held-out seeds 1000-1001; a check of the mechanism that fits
             in 10 minutes: 20 episodes is too short for the agents to learn much)

Full mode's 200 episodes is where learning shows: the reward-optimised set's mean return
goes from about -139 (episodes 1-100) to -68 (101-200) in BENCHMARKS.md's learning run,
and configurations that learn slowly (lr near 5e-6, eps_decay_episodes near 3000) are the
ones pruning should stop. Each study runs unpruned and with ``[pruner] type =
"hyperband"`` (``min_resource = report_every``, ``max_resource = episodes``,
``reduction_factor = 3``: first rungs at 20, 60 and 180 episodes in full mode, 4 and 12
in --quick), two trials in flight with one task of all seeds each, on a local Ray of this
machine's cores whose workers are started (and have imported the trainer) before anything
is timed. The budget model of studies/reproduce/budget.py (these networks cost 1.7 times
the reward-optimised set's per step) puts the full run (three unpruned studies, three
Hyperband ones at the target, six validations) at about 1.8 hours on a quiet 2-core
machine at 200 steps per episode (early episodes take about 140, a learned agent about
270), 2.7 hours at the model's 300.

For each run it records: env steps (the sum of every seed run's ``episode_steps`` history
in MLflow, counted before the validation; a pruned trial's seed runs hold its curves up to
its last report, and the few steps a cancelled task takes after that are not counted), the
sweep's wall time, the trial states, the best complete trial's tuning loss and CI, and its
held-out loss and CI: the best trial trained again on the held-out seeds and scored with
the study's loss, through the APIs ``lander validate STUDY --top-k 1 --seeds A-B`` runs
(:func:`studies.validation.plan_validation` and the engine over
:class:`studies.kinds.validation.ValidationKind`). Stores are SQLite files under --root
(default: a temporary folder, removed at the end); each finished run leaves
``ROOT/<study>/run.json``, and ``--resume`` on the same --root keeps those runs and redoes
the others from a clean folder, so a run of hours survives a killed session.

Target (issue #16): ``steps_ratio_hyperband`` (unpruned env steps / Hyperband env steps,
summed over the sampler seeds) >= 3, with Hyperband's best held-out loss inside the
unpruned one's CI for every sampler seed (the loss is the CI's upper end, so: at most
``heldout_ci_high_unpruned``). ``heldout_*`` scalars are means over the sampler seeds
(with one sampler seed, that run's numbers); ``runs`` has every run. ``--pruners
hyperband,median`` adds other learning-curve pruners (Optuna's default arguments; keys
``steps_ratio_median`` and so on). The sampler seeds are the repeats (--repeats is not
used). With two trials in flight, TPE's later trials and each pruning decision depend on
which trials have finished or reported when it asks, so a rerun can sample and prune other
trials (two --quick runs of the same unpruned study here took 45,073 and 44,867 steps).
"""

from __future__ import annotations

import argparse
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

from lander.vocabulary import EPISODE_PREFIX, RUN_SEED, TAG_KIND, TAG_VALIDATION
from studies.kind import Progress
from studies.spec import StudySpec, parse_spec, read_toml

BASE_SPEC = Path(__file__).resolve().parent.parent / "studies" / "specs" / "ch4-shaped-reward.toml"
STEPS_METRIC = f"{EPISODE_PREFIX}steps"
PRUNERS = ("hyperband", "successive-halving", "median")
"""Pruners this script can compare with none (learning-curve pruners, Optuna defaults)."""
TARGET_RATIO = 3.0


@dataclass(frozen=True)
class Size:
    """A study's size and the held-out seeds its best trial is validated on."""

    trials: int
    seeds: int
    episodes: int
    report_every: int
    startup_trials: int
    heldout: tuple[int, ...]
    sampler_seeds: tuple[int, ...]


FULL = Size(12, 4, 200, 20, 6, tuple(range(1000, 1004)), (0, 1, 2))
QUICK = Size(8, 2, 20, 4, 4, (1000, 1001), (0,))


def make_spec(size: Size, pruner: str, sampler_seed: int, seeds_per_task: int) -> StudySpec:
    """The reduced ch4-shaped-reward spec with ``pruner`` ("none" or a pruner type)."""
    data = read_toml(BASE_SPEC)
    data.update(
        name=f"pruning-{pruner}-s{sampler_seed}",
        seeds=size.seeds,
        episodes=size.episodes,
        n_trials=size.trials,
        sampler={**data.get("sampler", {}), "seed": sampler_seed},
        parallel={"trials_in_flight": 2, "seeds_per_task": seeds_per_task, "threads_per_task": 1},
    )
    data["sampler"]["n_startup_trials"] = size.startup_trials
    if pruner != "none":
        data["pruner"] = {"type": pruner, "report_every": size.report_every}
    return parse_spec(data, f"{BASE_SPEC.name} (reduced)")


class Printer:
    """Progress as one line per change of the engine's counts (the benchmark is logged)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.t0 = time.perf_counter()
        self.shown: tuple[str, int] | None = None

    def __call__(self, p: Progress) -> None:
        if (p.phase, p.done) == self.shown:
            return
        self.shown = (p.phase, p.done)
        details = " ".join(f"{k}={v}" for k, v in p.details.items())
        elapsed = time.perf_counter() - self.t0
        print(
            f"[{self.name}] {p.label or p.phase} {p.done}/{p.total} {p.unit}s "
            f"({elapsed:.0f} s) {details}",
            flush=True,
        )


def env_steps(tracking_uri: str, study: str) -> int:
    """Env steps of every tuning seed run of ``study``: their ``episode_steps`` summed."""
    from mlflow.tracking import MlflowClient

    from studies.validation import search_all

    client = MlflowClient(tracking_uri)
    experiment = client.get_experiment_by_name(study)
    assert experiment is not None, f"study {study!r} has no MLflow experiment"
    runs = search_all(client, experiment.experiment_id, f"tags.`{TAG_KIND}` = '{RUN_SEED}'")
    total = 0.0
    for run in runs:
        if TAG_VALIDATION in run.data.tags:  # a held-out seed's run, not tuning
            continue
        total += sum(m.value for m in client.get_metric_history(run.info.run_id, STEPS_METRIC))
    return int(total)


def trial_states(storage: str, study: str) -> dict[str, Any]:
    """How many trials ended in each state, and where the pruned ones stopped."""
    import optuna

    trials = optuna.load_study(study_name=study, storage=storage).get_trials(deepcopy=False)
    states: dict[str, int] = {}
    for t in trials:
        states[t.state.name] = states.get(t.state.name, 0) + 1
    pruned_at = sorted(
        int(t.user_attrs["pruned_at_episode"])
        for t in trials
        if "pruned_at_episode" in t.user_attrs
    )
    return {"states": states, "pruned_at_episodes": pruned_at}


def validate_best(
    spec: StudySpec, storage: str, tracking_uri: str, root: Path, heldout: tuple[int, ...]
) -> dict[str, Any]:
    """``lander validate STUDY --top-k 1 --seeds A-B`` (its APIs): the best complete trial
    trained again on ``heldout`` and scored with the study's loss."""
    from studies.engine import Engine, StudyError, SweepOptions
    from studies.kinds.validation import ValidationKind, ValidationSummary
    from studies.validation import plan_validation

    try:
        plan = plan_validation(spec.name, storage, tracking_uri, top_k=1, seeds=heldout, spec=spec)
    except StudyError as exc:  # e.g. every trial failed: a result of the run, recorded
        return {"note": str(exc)}
    engine = Engine(
        ValidationKind(plan), SweepOptions(storage=storage, tracking_uri=tracking_uri, root=root)
    )
    t0 = time.perf_counter()
    summary: ValidationSummary = engine.run(Printer(f"{spec.name} validate"))
    seconds = time.perf_counter() - t0
    print(summary.markdown, flush=True)
    row = summary.table.rows[0]
    return {
        "best_trial": row.trial,
        "tuning_loss": row.tuning_loss,
        "tuning_ci": list(row.tuning_ci),
        "heldout_loss": row.heldout_loss,
        "heldout_mean": row.heldout_mean,
        "heldout_ci": None if row.heldout_ci is None else list(row.heldout_ci),
        "note": row.note,
        "validation_wall_s": seconds,
    }


def _warm() -> int:
    import studies.worker  # noqa: F401  (the import is what a first task would pay for)

    time.sleep(2.0)  # hold the worker so that every CPU gets one of its own
    return os.getpid()


def warm_up(cpus: int) -> None:
    """Start one Ray worker per CPU and import the trainer there (not timed)."""
    import ray

    remote = ray.remote(num_cpus=1, max_retries=0)(_warm)
    ray.get([remote.remote() for _ in range(cpus)])


def run_one(size: Size, pruner: str, sampler_seed: int, root: Path) -> dict[str, Any]:
    """One study (sweep, env steps, validation of its best trial) in its own stores."""
    from studies.engine import SweepOptions, default_storage, default_tracking_uri, run_sweep

    spec = make_spec(size, pruner, sampler_seed, seeds_per_task=size.seeds)
    folder = root / spec.name
    folder.mkdir(parents=True, exist_ok=True)
    storage, tracking = str(default_storage(folder)), str(default_tracking_uri(folder))
    print(
        f"== {spec.name}: {size.trials} trials x {size.seeds} seeds x {size.episodes} episodes",
        flush=True,
    )
    t0 = time.perf_counter()
    summary = run_sweep(spec, SweepOptions(root=folder), Printer(spec.name))
    wall = time.perf_counter() - t0
    steps = env_steps(tracking, spec.name)
    # Held-out seeds batched so that every core has a task (a seed's result does not
    # depend on which seeds share its batch).
    per_task = max(1, len(size.heldout) // max(1, os.cpu_count() or 1))
    heldout_spec = make_spec(size, pruner, sampler_seed, seeds_per_task=per_task)
    validated = validate_best(heldout_spec, storage, tracking, folder, size.heldout)
    return {
        "pruner": pruner,
        "sampler_seed": sampler_seed,
        "study": spec.name,
        "env_steps": steps,
        "wall_s": wall,
        "finished": summary.finished,
        "pruned": summary.pruned,
        **trial_states(storage, spec.name),
        **validated,
    }


def key(pruner: str) -> str:
    return "unpruned" if pruner == "none" else pruner.replace("-", "_")


def mean_of(runs: list[dict[str, Any]], field: str) -> float | None:
    values = [r[field] for r in runs if r.get(field) is not None]
    return statistics.fmean(values) if values and len(values) == len(runs) else None


def aggregate(runs: list[dict[str, Any]], pruners: list[str]) -> dict[str, Any]:
    """Per pruner: steps and time summed over sampler seeds, losses averaged; ratios and
    the target against the unpruned runs of the same sampler seeds."""
    out: dict[str, Any] = {}
    by = {p: [r for r in runs if r["pruner"] == p] for p in ["none", *pruners]}
    for p, rs in by.items():
        k = key(p)
        out[f"env_steps_{k}"] = sum(r["env_steps"] for r in rs)
        out[f"wall_s_{k}"] = sum(r["wall_s"] for r in rs)
        out[f"tuning_loss_{k}"] = mean_of(rs, "tuning_loss")
        out[f"heldout_loss_{k}"] = mean_of(rs, "heldout_loss")
        cis = [r["heldout_ci"] for r in rs if r.get("heldout_ci") is not None]
        complete = bool(cis) and len(cis) == len(rs)
        out[f"heldout_ci_low_{k}"] = statistics.fmean(c[0] for c in cis) if complete else None
        out[f"heldout_ci_high_{k}"] = statistics.fmean(c[1] for c in cis) if complete else None
    base = {r["sampler_seed"]: r for r in by["none"]}
    for p in pruners:
        k = key(p)
        steps = out[f"env_steps_{k}"]
        ratio = out["env_steps_unpruned"] / steps if steps else None
        out[f"steps_ratio_{k}"] = ratio
        out[f"wall_ratio_{k}"] = out["wall_s_unpruned"] / out[f"wall_s_{k}"]
        inside = []
        for r in by[p]:
            ci = base[r["sampler_seed"]].get("heldout_ci")
            held = r.get("heldout_loss")
            inside.append(ci is not None and held is not None and held <= ci[1])
        out[f"heldout_inside_unpruned_ci_{k}"] = inside
        out[f"target_hit_{k}"] = bool(ratio is not None and ratio >= TARGET_RATIO and all(inside))
    return out


def main() -> None:
    p = parser(__doc__.splitlines()[0])
    add_root_options(p)
    p.add_argument(
        "--pruners",
        type=pruner_list,
        default=["hyperband"],
        help=f"pruners to compare with none, comma-separated; allowed: {', '.join(PRUNERS)}",
    )
    args = p.parse_args()
    check_root(p, args)
    size = QUICK if args.quick else FULL
    import ray

    t0 = time.perf_counter()
    cpus = os.cpu_count() or 1
    start_local_ray(cpus)
    warm_up(cpus)
    root = (args.root or Path(tempfile.mkdtemp(prefix="pruning-bench-"))).resolve()
    runs = []
    try:
        for seed in size.sampler_seeds:
            for pruner in ["none", *args.pruners]:
                folder = root / make_spec(size, pruner, seed, size.seeds).name
                runs.append(resumed_or_run(folder, partial(run_one, size, pruner, seed, root)))
    finally:
        ray.shutdown()
        if args.root is None:
            shutil.rmtree(root, ignore_errors=True)
    write_json(
        args.json,
        {
            "machine": machine(),
            "quick": args.quick,
            "study": {
                "base_spec": "studies/specs/ch4-shaped-reward.toml",
                "trials": size.trials,
                "seeds": size.seeds,
                "episodes": size.episodes,
                "n_startup_trials": size.startup_trials,
                "report_every": size.report_every,
                "heldout_seeds": list(size.heldout),
                "sampler_seeds": list(size.sampler_seeds),
            },
            "total_wall_s": time.perf_counter() - t0,
            **aggregate(runs, args.pruners),
            "runs": runs,
        },
    )


def pruner_list(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    bad = [n for n in names if n not in PRUNERS]
    if bad or not names:
        raise argparse.ArgumentTypeError(
            f"{text!r}: unknown pruner {', '.join(bad) or '(none)'}; allowed: {', '.join(PRUNERS)}"
        )
    return list(dict.fromkeys(names))


if __name__ == "__main__":
    main()
