"""``lander sweep`` and ``lander quickstart``: run or resume a study from a TOML spec.

Every spec runs on the one study engine (``studies.engine``): a TPE/grid spec as the
Optuna kind, an eqlm-grid spec as the grid kind. Every input (spec, options, stores, Ray
address) is checked before any work starts, so that bad input is one line on stderr, exit
status 2, and nothing written; a study that already has its trial count says so and starts
no Ray. Ctrl-C, SIGTERM and SIGHUP stop a sweep cleanly: its running trials are marked
interrupted and re-queued, and it exits 128 + the signal (130, 143, 129).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from cli import options
from cli.args import positive_int, spec_path
from cli.progress import progress_bar
from studies.engine.signals import stop_status
from studies.errors import StudyError
from studies.kind import Progress
from studies.spec import StudySpec
from studies.stores import (
    check_ray_address,
    check_storage_url,
    check_tracking_uri,
    default_storage,
    default_tracking_uri,
    mask_url,
)


def pretrain_init(text: str) -> tuple[int, int]:
    """``P,I``: a (pretraining run, initialisation) pair of the grid, e.g. ``3,5``."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected PRETRAIN,INIT (two integers >= 0), e.g. 3,5"
        )
    return int(parts[0]), int(parts[1])


def _sweep_parents() -> list[argparse.ArgumentParser]:
    return [
        options.storage("Optuna storage URL or journal:PATH"),
        options.tracking_uri("MLflow tracking URI"),
        options.ray_address(),
        options.root("folder of the default storages (default: runs/)"),
    ]


def _n_trials(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--n-trials",
        type=positive_int,
        default=None,
        help="override the spec's trial count (>= 1)",
    )


def add_parser(sub: Any) -> None:
    """``sweep`` and ``quickstart`` (the bundled quickstart spec, same options)."""
    p = sub.add_parser(
        "sweep",
        parents=_sweep_parents(),
        help="run or resume a study from a TOML spec",
        description=(
            "Run or resume a study (TPE, grid, PBT or the chapter-6 EQLM grid) from a TOML "
            "spec; running the same command again resumes it."
        ),
    )
    p.add_argument(
        "spec",
        type=spec_path,
        help="a study spec: a TOML file, or the name of a bundled one (e.g. quickstart.toml, "
        "ch4-shaped-reward.toml, eqlm-grid.toml)",
    )
    _n_trials(p)
    p.add_argument(
        "--refine",
        type=pretrain_init,
        default=None,
        metavar="P,I",
        help="eqlm-grid only: run more update seeds for pretraining run P, init I",
    )
    p.add_argument(
        "--extra-seeds",
        type=positive_int,
        default=None,
        metavar="N",
        help="eqlm-grid with --refine: how many more seeds (default 32)",
    )
    p.set_defaults(func=run)

    q = sub.add_parser(
        "quickstart",
        parents=_sweep_parents(),
        help="a small real TPE sweep on embedded defaults",
    )
    _n_trials(q)
    q.set_defaults(func=run_quickstart, spec=None, refine=None, extra_seeds=None)


class Bars:
    """One progress bar per phase of the engine's :class:`~studies.kind.Progress`."""

    def __init__(self) -> None:
        self.bar: Any = None
        self.phase: str | None = None

    def __call__(self, p: Progress) -> None:
        finished = 0 < p.total <= p.done
        if p.phase != self.phase or self.bar is None:
            if p.phase == self.phase and finished:
                return  # its bar closed at 100 %: a repeated last report
            self.close()
            self.bar = progress_bar(
                total=p.total, initial=p.done, unit=p.unit, desc=p.label or p.phase
            )
            self.phase = p.phase
        self.bar.total = p.total
        if p.details:  # drawn by the update below (off a terminal, only every so often)
            self.bar.set_postfix(dict(p.details), refresh=False)
        self.bar.update(p.done - self.bar.n)
        if finished:  # closed now, not when the next phase starts (set-up may come first)
            self.close()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _root_option(root: Path) -> str:
    return "" if root == options.DEFAULT_ROOT else f" --root {root}"


def _store_option(option: str, url: str, default: str, root: Path) -> str:
    """The option a later command needs to find ``url`` (nothing for the default)."""
    return _root_option(root) if url == default else f" {option} {mask_url(url)}"


def run(args: argparse.Namespace) -> int:
    from studies.eqlm_grid import GridSpec
    from studies.spec_files import read_spec

    spec = read_spec(args.spec)
    if isinstance(spec, GridSpec):
        return _run_grid(args, spec)
    if args.refine is not None or args.extra_seeds is not None:
        raise ValueError(
            f"--refine/--extra-seeds: only for an eqlm-grid spec; {args.spec} is a {spec.kind} spec"
        )
    assert isinstance(spec, StudySpec)
    storage = args.storage or spec.storage or default_storage(args.root)
    tracking, named = options.chosen_tracking(args, spec.tracking_uri, args.spec)
    check_storage_url(storage, "--storage" if args.storage else f"{args.spec}: storage")
    check_tracking_uri(tracking, named)
    check_ray_address(args.ray_address)
    if spec.kind == "pbt":
        return _run_pbt(args, spec, storage, tracking)

    from studies.engine import StudyDriver, SweepInterrupted, SweepOptions

    sweep_options = SweepOptions(args.n_trials, storage, tracking, args.ray_address, args.root)
    # Opens the stores and checks the study (changed spec, another driver) before Ray starts.
    driver = StudyDriver(spec, sweep_options)
    trials = driver.trials
    if trials.nothing_to_run():
        n_failed = trials.failed()
        failed = f", {n_failed} of them failed (see `lander ui`)" if n_failed else ""
        more = (
            "a grid runs each point once: name the spec anew to run it again"
            if spec.kind == "grid"
            else "raise --n-trials to run more"
        )
        has = (
            trials.stopped  # a grid: "all N points of the grid have been run"
            if spec.kind == "grid" and trials.stopped
            else f"already has {trials.counted()} of {trials.n_trials} trials"
        )
        print(f"study {spec.name!r}: {has}{failed}; nothing to run ({more})")
        return 0
    assert trials.study is not None
    if trials.study.get_trials(deepcopy=False):
        print(
            f"study {spec.name!r}: resuming with {trials.counted()} of {trials.n_trials} "
            "trials counted",
            file=sys.stderr,
        )
    bars = Bars()
    try:
        summary = driver.run(bars)
    except SweepInterrupted as stop:
        bars.close()
        print(
            f"lander {args.command}: interrupted; {stop.interrupted} running trials marked "
            "interrupted and re-queued; run the same command to resume",
            file=sys.stderr,
        )
        return stop_status()
    finally:
        bars.close()
    name, root = summary.study_name, args.root
    at_storage = _store_option("--storage", storage, default_storage(root), root)
    at_tracking = _store_option("--tracking-uri", tracking, default_tracking_uri(root), root)
    parts = [
        f"{n} of them {what}"
        for n, what in ((summary.pruned, "pruned"), (summary.failed, "failed"))
        if n
    ]
    more = f" ({', '.join(parts)})" if parts else ""
    print(f"\nstudy {name!r}: {summary.finished} trials finished{more}")
    if summary.failed:
        print(
            f"failed trials and why: lander export {name} --all{_root_option(args.root)}",
            file=sys.stderr,
        )
    if summary.best_value is not None:
        print(f"best loss {summary.best_value:.4f} with {summary.best_params}")
    print(f"Optuna storage: {mask_url(summary.storage)}")
    print(f"MLflow store:   {mask_url(summary.tracking_uri)} (experiment {summary.experiment_id})")
    print(f"MLflow UI:        lander ui{at_tracking}")
    print(f"trials table:     lander export {name}{at_storage} --out {root}/{name}-trials.md")
    report = f"lander report --experiment {name}{at_tracking} --out {root}/{name}-report"
    print(f"HTML report:      {report}")
    print(f"Optuna dashboard: lander dashboard {name}{at_storage}")
    if "***" in at_storage + at_tracking:
        print("(*** stands for your password: type the full URL)")
    if summary.finished and summary.failed == summary.finished:
        print(f"lander sweep: every trial of study {name!r} failed", file=sys.stderr)
        return 1
    return 0


def _run_grid(args: argparse.Namespace, spec: Any) -> int:
    from studies.engine import Engine, SweepOptions
    from studies.eqlm_grid import check_refine
    from studies.kinds.eqlm_grid import GridKind

    for option, value in (("--n-trials", args.n_trials), ("--storage", args.storage)):
        if value is not None:
            raise ValueError(f"{option}: not used by an eqlm-grid spec ({args.spec})")
    if args.extra_seeds is not None and args.refine is None:
        raise ValueError("--extra-seeds: needs --refine P,I (the pair to give more seeds)")
    extra_seeds = 32 if args.extra_seeds is None else args.extra_seeds
    check_refine(spec, args.refine, extra_seeds)
    if spec.pretrain.demos is not None and not Path(spec.pretrain.demos).is_file():
        raise StudyError(
            f"{args.spec}: pretrain.demos = {spec.pretrain.demos!r} does not exist "
            "(make it with `lander demos --state raw --out FILE`)"
        )
    uri, named = options.chosen_tracking(args, spec.tracking_uri, args.spec)
    check_tracking_uri(uri, named)
    check_ray_address(args.ray_address)
    engine = Engine(
        GridKind(spec, args.refine, extra_seeds),
        SweepOptions(tracking_uri=uri, ray_address=args.ray_address, root=args.root),
    )
    bars = Bars()
    try:  # an interrupt keeps the finished cells; it ends as any stop does (128 + the signal)
        result = engine.run(bars)
    finally:
        bars.close()
    root, name = args.root, spec.name
    at = _store_option("--tracking-uri", uri, default_tracking_uri(root), root)
    print(
        f"\ngrid {name!r}: {result['cells_finished']} cells finished "
        f"({result['cells_run']} run now), {result['pretrain_runs']} pretraining runs"
    )
    print(f"MLflow store: {mask_url(uri)} (experiment {result['experiment_id']})")
    print(f"Pareto table: lander pareto --experiment {name}{at} --format md")
    print(f"HTML report:  lander report --experiment {name}{at} --out {root}/{name}-report")
    print(f"MLflow UI:    lander ui{at}")
    if args.refine is None:
        more = f"lander sweep {args.spec} --refine P,I --extra-seeds N{_root_option(root)}"
        print(f"more seeds:   {more}")
    return 0


def _run_pbt(args: argparse.Namespace, spec: StudySpec, storage: str, tracking: str) -> int:
    """A population study (``kind = "pbt"``) on the engine, through Ray Tune."""
    from studies.engine import Engine, SweepInterrupted, SweepOptions
    from studies.kinds.pbt import PBTKind

    if args.n_trials is not None:
        raise ValueError(
            f"--n-trials: not used by a pbt spec ({args.spec}); its size is [pbt] population"
        )
    kind = PBTKind(spec)
    engine = Engine(kind, SweepOptions(None, storage, tracking, args.ray_address, args.root))
    if kind.nothing_to_run():
        print(f"population {spec.name!r}: every member is trained; nothing to run")
        return 0
    if kind.recorded():
        assert spec.pbt is not None
        print(
            f"population {spec.name!r}: resuming with {kind.unfinished()} of "
            f"{spec.pbt.population} members unfinished (Tune restores their checkpoints)",
            file=sys.stderr,
        )
    bars = Bars()
    try:
        summary = engine.run(bars)
    except SweepInterrupted as stop:
        bars.close()
        print(
            f"lander {args.command}: interrupted; {stop.interrupted} members unfinished (Tune "
            "keeps their checkpoints); run the same command to resume",
            file=sys.stderr,
        )
        return stop_status()
    finally:
        bars.close()
    root, name = args.root, summary.study_name
    at = _store_option("--tracking-uri", tracking, default_tracking_uri(root), root)
    failed = f" ({summary.failed} failed)" if summary.failed else ""
    print(f"\npopulation {name!r}: {summary.finished} of {summary.population} members{failed}")
    if summary.best_value is not None:
        print(
            f"best member {summary.best_member}: loss {summary.best_value:.4f}, ending with "
            f"{_assignments(summary.best_params)}; lineage: {summary.best_lineage}"
        )
    print(f"MLflow store:     {summary.tracking_uri} (experiment {summary.experiment_id})")
    print(f"Tune experiment:  {summary.tune_path}")
    print(f"MLflow UI:        lander ui{at}")
    print(f"HTML report:      lander report --experiment {name}{at} --out {root}/{name}-report")
    return 0


def _assignments(params: dict[str, str]) -> str:
    """``lr=0.0001, gamma=0.99``: MLflow's parameter strings as a user writes them."""
    return ", ".join(f"{k}={v}" for k, v in params.items()) or "(no parameters)"


def run_quickstart(args: argparse.Namespace) -> int:
    from studies.spec_files import bundled_spec

    args.spec = bundled_spec("quickstart.toml")
    return run(args)
