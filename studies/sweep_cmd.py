"""``lander sweep``, ``lander export`` and ``lander ui``."""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
from importlib import resources
from pathlib import Path
from typing import Any

from tqdm import tqdm

from studies.engine import Progress, SweepOptions, default_tracking_uri, run_sweep
from studies.spec import load_spec


def bundled_spec(name: str) -> Path:
    """Path of a spec shipped in ``studies/specs`` (e.g. ``quickstart.toml``)."""
    return Path(str(resources.files("studies") / "specs" / name))


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("sweep", help="run or resume a study from a TOML spec")
    p.add_argument("spec", type=Path, help="study spec (see studies/specs/)")
    _sweep_options(p)
    p.set_defaults(func=cmd_sweep)

    q = sub.add_parser("quickstart", help="a small real TPE sweep on embedded defaults")
    _sweep_options(q)
    q.set_defaults(func=cmd_quickstart, spec=None)

    e = sub.add_parser("export", help="write a study's trials table (and parallel plot)")
    e.add_argument("study", help="study name")
    e.add_argument("--storage", default=None, help="Optuna storage URL (default runs/optuna.db)")
    e.add_argument("--format", choices=["csv", "md"], default="md")
    e.add_argument("--out", type=Path, default=None, help="file (default: stdout)")
    e.add_argument(
        "--plot",
        type=Path,
        default=None,
        help="also write the parallel-coordinate plot as PLOT.png and PLOT.html",
    )
    e.add_argument("--root", type=Path, default=Path("runs"))
    e.set_defaults(func=cmd_export)

    c = sub.add_parser("changed-env", help="online EQLM in the changed environment (§6.3.4)")
    c.add_argument("spec", type=Path, help="the eqlm-grid spec whose runs to use")
    c.add_argument("--pretrain", type=int, required=True)
    c.add_argument("--init", type=int, required=True)
    c.add_argument("--max-exponent", type=int, default=8, help="N_ep = 2^1 .. 2^max")
    c.add_argument("--seeds", type=int, default=10)
    c.add_argument("--test-episodes", type=int, default=500)
    c.add_argument("--terminal-descent", action="store_true")
    c.add_argument("--tracking-uri", default=None)
    c.add_argument("--root", type=Path, default=Path("runs"))
    c.add_argument("--out", type=Path, required=True)
    c.set_defaults(func=cmd_changed_env)

    u = sub.add_parser("ui", help="open the MLflow UI on the project's store (127.0.0.1)")
    u.add_argument("--tracking-uri", default=None)
    u.add_argument("--port", type=int, default=5000)
    u.add_argument("--root", type=Path, default=Path("runs"))
    u.set_defaults(func=cmd_ui)


def _sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--n-trials", type=int, default=None, help="override the spec's trial count")
    p.add_argument("--storage", default=None, help="Optuna storage URL or journal:PATH")
    p.add_argument("--tracking-uri", default=None, help="MLflow tracking URI")
    p.add_argument(
        "--ray-address",
        default=os.environ.get("RAY_ADDRESS"),
        help="join a Ray cluster (default: RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument(
        "--root",
        type=Path,
        default=Path("runs"),
        help="folder of the default storages (default: runs/)",
    )


def _bar(total: int) -> Any:
    bar = tqdm(total=total, unit="trial", desc="sweep", dynamic_ncols=True)

    def update(p: Progress) -> None:
        bar.total = p.total
        bar.update(p.done - bar.n)
        best = "-" if p.best is None else f"{p.best:.3f}"
        bar.set_postfix(running=p.running, best=best, seeds_per_s=f"{p.seeds_per_s:.2f}")

    return bar, update


def cmd_sweep(args: argparse.Namespace) -> int:
    import tomllib

    if args.spec.is_file() and tomllib.loads(args.spec.read_text()).get("kind") == "eqlm-grid":
        return _cmd_grid(args)
    spec = load_spec(args.spec)
    options = SweepOptions(
        args.n_trials, args.storage, args.tracking_uri, args.ray_address, args.root
    )
    bar, update = _bar(options.n_trials or spec.total_trials)
    try:
        summary = run_sweep(spec, options, update)
    finally:
        bar.close()
    print(f"\nstudy {summary.study_name!r}: {summary.finished} trials finished")
    if summary.best_value is not None:
        print(f"best loss {summary.best_value:.4f} with {summary.best_params}")
    print(f"Optuna storage: {summary.storage}")
    print(f"MLflow store:   {summary.tracking_uri} (experiment {summary.experiment_id})")
    print(f"open the MLflow UI:  lander ui --tracking-uri {summary.tracking_uri}")
    print(f"trials table:        lander export {summary.study_name} --storage {summary.storage}")
    return 0


def _cmd_grid(args: argparse.Namespace) -> int:
    from studies.eqlm_grid import load_grid_spec, run_grid

    spec = load_grid_spec(args.spec)
    uri = args.tracking_uri or spec.tracking_uri or default_tracking_uri(args.root)
    bar = tqdm(total=spec.pretrain.runs * spec.inits * spec.seeds, unit="cell", desc="grid")

    def update(done: int, total: int) -> None:
        bar.update(done - bar.n)

    refine: tuple[int, int] | None = None
    if args.refine:
        parts = args.refine.split(",")
        if len(parts) != 2 or not all(p.strip().isdigit() for p in parts):
            raise ValueError(f"--refine {args.refine!r}: expected PRETRAIN,INIT, e.g. 3,5")
        refine = (int(parts[0]), int(parts[1]))
    try:
        result = run_grid(
            spec,
            uri,
            args.root,
            args.ray_address,
            update,
            refine=refine,
            extra_seeds=args.extra_seeds,
        )
    finally:
        bar.close()
    print(
        f"\ngrid {spec.name!r}: {result['cells_finished']} cells finished "
        f"({result['cells_run']} run now), {result['pretrain_runs']} pretraining runs"
    )
    print(f"MLflow store: {uri} (experiment {result['experiment_id']})")
    print(f"Pareto table: lander pareto --experiment {spec.name} --tracking-uri {uri}")
    return 0


def cmd_quickstart(args: argparse.Namespace) -> int:
    args.spec = bundled_spec("quickstart.toml")
    return cmd_sweep(args)


def trials_frame(study_name: str, storage: str) -> Any:
    import optuna

    from studies.engine import open_storage

    study = optuna.load_study(study_name=study_name, storage=open_storage(storage))
    frame = study.trials_dataframe(
        attrs=("number", "value", "state", "params", "user_attrs", "duration")
    )
    drop = [c for c in frame.columns if c in ("user_attrs_mlflow_run_id",)]
    return study, frame.drop(columns=drop)


def cmd_export(args: argparse.Namespace) -> int:
    from studies.engine import default_storage

    storage = args.storage or default_storage(args.root)
    study, frame = trials_frame(args.study, storage)
    text = frame.to_csv(index=False) if args.format == "csv" else frame.to_markdown(index=False)
    if args.out is None:
        print(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text)
        print(f"wrote {args.out}")
    if args.plot is not None:
        from studies.plots import write_parallel_coordinates

        png, html = write_parallel_coordinates(study, args.plot)
        print(f"wrote {png} and {html}")
    return 0


def cmd_ui(args: argparse.Namespace) -> int:
    uri = args.tracking_uri or default_tracking_uri(args.root)
    url = f"http://127.0.0.1:{args.port}"
    print(f"MLflow UI on {url} (store {uri}); Ctrl-C stops it")
    cmd = [
        sys.executable,
        "-m",
        "mlflow",
        "ui",
        "--backend-store-uri",
        uri,
        "--host",
        "127.0.0.1",
        "--port",
        str(args.port),
    ]
    sys.stdout.flush()  # the URL line before the server's own output
    return subprocess.call(cmd)


def cmd_changed_env(args: argparse.Namespace) -> int:
    from studies.changed_env import changed_env_study, plot_figure_6_7, table_6_7
    from studies.eqlm_grid import load_grid_spec

    grid = load_grid_spec(args.spec)
    uri = args.tracking_uri or grid.tracking_uri or default_tracking_uri(args.root)
    frame = changed_env_study(
        grid,
        uri,
        args.pretrain,
        args.init,
        range(1, args.max_exponent + 1),
        args.seeds,
        args.test_episodes,
        args.terminal_descent,
    )
    args.out.mkdir(parents=True, exist_ok=True)
    frame.to_csv(args.out / "changed_env.csv", index=False)
    plot_figure_6_7(frame, args.out / "figure_6_7.png")
    table = table_6_7(frame)
    (args.out / "table_6_7.md").write_text(table.to_markdown(index=False, floatfmt=".3f"))
    print(table.to_markdown(index=False, floatfmt=".3f"))
    print(f"wrote {args.out}/changed_env.csv, figure_6_7.png and table_6_7.md")
    return 0
