"""``lander sweep``, ``lander quickstart``, ``lander export``, ``lander changed-env`` and
``lander ui``.

Every command checks its input (spec, options, stores, Ray address) before any work
starts, so that bad input is one line on stderr, exit status 2, and nothing written.
"""

from __future__ import annotations

import argparse
import html
import os
import socket
import sys
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from tqdm import tqdm

from studies.cli_args import (
    nonnegative_int,
    output_dir,
    output_file,
    port,
    positive_int,
)
from studies.errors import StudyError
from studies.spec import SpecError, StudySpec, parse_spec
from studies.stores import (
    default_storage,
    default_tracking_uri,
    mask_url,
    open_storage,
    open_tracking,
    probe_server,
)

UI_LANDING = "#/experiments?workflowType=machine_learning"
"""Where ``lander ui`` sends the browser: MLflow 3's experiments list in its classic
(machine-learning) view; without ``workflowType`` it opens the GenAI view, which shows
no runs."""


def bundled_spec(name: str) -> Path:
    """Path of a spec shipped in ``studies/specs`` (e.g. ``quickstart.toml``)."""
    return Path(str(resources.files("studies") / "specs" / name))


# ------------------------------------------------------------------------ parsers


def pretrain_init(text: str) -> tuple[int, int]:
    """``P,I``: a (pretraining run, initialisation) pair of the grid, e.g. ``3,5``."""
    parts = [p.strip() for p in text.split(",")]
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected PRETRAIN,INIT (two integers >= 0), e.g. 3,5"
        )
    return int(parts[0]), int(parts[1])


def add_parsers(sub: Any) -> None:
    p = sub.add_parser("sweep", help="run or resume a study from a TOML spec")
    p.add_argument("spec", type=Path, help="study spec (see studies/specs/)")
    _sweep_options(p)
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
    p.set_defaults(func=cmd_sweep)

    q = sub.add_parser("quickstart", help="a small real TPE sweep on embedded defaults")
    _sweep_options(q)
    q.set_defaults(func=cmd_quickstart, spec=None, refine=None, extra_seeds=None)

    e = sub.add_parser("export", help="write a study's trials table (and parallel plot)")
    e.add_argument("study", help="study name")
    e.add_argument("--storage", default=None, help="Optuna storage URL (default ROOT/optuna.db)")
    e.add_argument(
        "--format",
        choices=["csv", "md", "html"],
        default=None,
        help="table format (default: from --out's suffix, else md)",
    )
    e.add_argument("--out", type=output_file, default=None, help="file (default: stdout)")
    e.add_argument(
        "--all",
        action="store_true",
        help="also list failed, interrupted, pruned and running trials (default: complete only)",
    )
    e.add_argument(
        "--plot",
        type=output_file,
        default=None,
        metavar="STEM",
        help="also write the parallel-coordinate plot as STEM.png and STEM.html",
    )
    e.add_argument("--root", type=Path, default=Path("runs"))
    e.set_defaults(func=cmd_export)

    c = sub.add_parser("changed-env", help="online EQLM in the changed environment (§6.3.4)")
    c.add_argument("spec", type=Path, help="the eqlm-grid spec whose runs to use")
    c.add_argument("--pretrain", type=nonnegative_int, required=True, help="pretraining run")
    c.add_argument("--init", type=nonnegative_int, required=True, help="initialisation")
    c.add_argument(
        "--max-exponent", type=positive_int, default=8, help="N_ep = 2^1 .. 2^max (>= 1)"
    )
    c.add_argument("--seeds", type=positive_int, default=10, help="update seeds (>= 1)")
    c.add_argument("--test-episodes", type=positive_int, default=500, help="test episodes (>= 1)")
    c.add_argument("--terminal-descent", action="store_true")
    c.add_argument("--tracking-uri", default=None)
    c.add_argument("--root", type=Path, default=Path("runs"))
    c.add_argument("--out", type=output_dir, required=True, help="folder for the results")
    c.set_defaults(func=cmd_changed_env)

    u = sub.add_parser("ui", help="open the MLflow UI on the project's store (127.0.0.1)")
    u.add_argument("--tracking-uri", default=None)
    u.add_argument("--port", type=port, default=5000)
    u.add_argument(
        "--workers",
        type=positive_int,
        default=2,
        help="server worker processes (default 2; MLflow's own default is 4)",
    )
    u.add_argument("--root", type=Path, default=Path("runs"))
    u.set_defaults(func=cmd_ui)


def _sweep_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--n-trials",
        type=positive_int,
        default=None,
        help="override the spec's trial count (>= 1)",
    )
    p.add_argument("--storage", default=None, help="Optuna storage URL or journal:PATH")
    p.add_argument("--tracking-uri", default=None, help="MLflow tracking URI")
    p.add_argument(
        "--ray-address",
        default=os.environ.get("RAY_ADDRESS"),
        help="join a Ray cluster, HOST:PORT (default: RAY_ADDRESS, else a local Ray)",
    )
    p.add_argument(
        "--root",
        type=Path,
        default=Path("runs"),
        help="folder of the default storages (default: runs/)",
    )


# ----------------------------------------------------------------- validation


def read_spec(path: Path) -> Any:
    """A TPE/grid :class:`StudySpec` or an eqlm-grid ``GridSpec`` from a TOML file.

    Raises:
        SpecError: one line naming the file (and the field).
    """
    from studies.eqlm_grid import parse_grid_spec

    if not path.is_file():
        raise SpecError(f"{path}: no such spec file")
    try:
        data = tomllib.loads(path.read_text())
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise SpecError(f"{path}: not valid TOML ({exc})") from None
    if data.get("kind") == "eqlm-grid":
        return parse_grid_spec(data, str(path))
    return parse_spec(data, str(path))


_STORAGE_SCHEMES = {"sqlite": None, "postgresql": 5432, "mysql": 3306}


def check_storage_url(url: str, what: str) -> None:
    """Reject an unknown scheme and a server that does not answer; creates nothing."""
    shown = mask_url(url)
    if url.startswith("journal:"):
        if not url[len("journal:") :].strip():
            raise ValueError(f"{what} {shown!r}: journal: needs a file, e.g. journal:runs/j.log")
        return
    scheme = urlsplit(url).scheme.split("+")[0]
    if scheme not in _STORAGE_SCHEMES:
        raise ValueError(
            f"{what} {shown!r}: unknown scheme {scheme!r}; use sqlite:////ABS/PATH.db, "
            "postgresql://USER@HOST:PORT/DB, mysql://USER@HOST:PORT/DB or journal:PATH"
        )
    default_port = _STORAGE_SCHEMES[scheme]
    host = urlsplit(url).hostname
    if default_port is not None and host:
        probe_server(host, urlsplit(url).port or default_port, f"{what} {shown}:")


def check_tracking_uri(uri: str, what: str) -> None:
    """Reject an unknown scheme and a server that does not answer; creates nothing."""
    parts = urlsplit(uri)
    missing_sqlite = uri.startswith("sqlite:///") and not Path(uri[len("sqlite:///") :]).exists()
    missing_folder = parts.scheme == "file" and not Path(parts.path).exists()
    if missing_sqlite or missing_folder:
        return  # a new local store: created when the sweep starts
    try:
        open_tracking(uri, create=False)
    except StudyError as exc:
        raise StudyError(f"{what}: {exc}") from None


def check_ray_address(address: str | None) -> None:
    """Probe a ``HOST:PORT`` Ray address before anything starts (seconds, not minutes)."""
    if address in (None, "", "local", "auto"):
        return
    assert address is not None
    target = address.split("://", 1)[-1]
    host, _, port_text = target.rpartition(":")
    if not host or not port_text.isdigit():
        raise ValueError(
            f"--ray-address {address!r}: expected HOST:PORT, ray://HOST:PORT, auto or local"
        )
    probe_server(host, int(port_text), "--ray-address")


# ----------------------------------------------------------------------- sweep


def _bar(total: int) -> Any:
    bar = tqdm(total=total, unit="trial", desc="sweep", dynamic_ncols=True)

    def update(p: Any) -> None:
        bar.total = p.total
        bar.update(p.done - bar.n)
        best = "-" if p.best is None else f"{p.best:.3f}"
        bar.set_postfix(running=p.running, best=best, seeds_per_s=f"{p.seeds_per_s:.2f}")

    return bar, update


def _root_option(root: Path) -> str:
    return "" if root == Path("runs") else f" --root {root}"


def _store_option(option: str, url: str, default: str, root: Path) -> str:
    """The option a later command needs to find ``url`` (nothing for the default)."""
    return _root_option(root) if url == default else f" {option} {mask_url(url)}"


def cmd_sweep(args: argparse.Namespace) -> int:
    from studies.eqlm_grid import GridSpec

    spec = read_spec(args.spec)
    if isinstance(spec, GridSpec):
        return _cmd_grid(args, spec)
    if args.refine is not None or args.extra_seeds is not None:
        raise ValueError(
            f"--refine/--extra-seeds: only for an eqlm-grid spec; {args.spec} is a {spec.kind} spec"
        )
    assert isinstance(spec, StudySpec)
    storage = args.storage or spec.storage or default_storage(args.root)
    tracking = args.tracking_uri or spec.tracking_uri or default_tracking_uri(args.root)
    check_storage_url(storage, "--storage" if args.storage else f"{args.spec}: storage")
    check_tracking_uri(
        tracking, "--tracking-uri" if args.tracking_uri else f"{args.spec}: tracking_uri"
    )
    check_ray_address(args.ray_address)

    from studies.engine import SweepOptions, run_sweep

    options = SweepOptions(args.n_trials, storage, tracking, args.ray_address, args.root)
    bar, update = _bar(options.n_trials or spec.total_trials)
    try:
        summary = run_sweep(spec, options, update)
    finally:
        bar.close()
    name, root = summary.study_name, args.root
    at_storage = _store_option("--storage", storage, default_storage(root), root)
    at_tracking = _store_option("--tracking-uri", tracking, default_tracking_uri(root), root)
    print(f"\nstudy {name!r}: {summary.finished} trials finished")
    if summary.best_value is not None:
        print(f"best loss {summary.best_value:.4f} with {summary.best_params}")
    print(f"Optuna storage: {mask_url(summary.storage)}")
    print(f"MLflow store:   {mask_url(summary.tracking_uri)} (experiment {summary.experiment_id})")
    print(f"MLflow UI:        lander ui{at_tracking}")
    print(f"trials table:     lander export {name}{at_storage} --out {root}/{name}-trials.md")
    print(f"HTML report:      lander report --experiment {name}{at_tracking} --out {root}/report")
    print(f"Optuna dashboard: lander dashboard {name}{at_storage}")
    if "***" in at_storage + at_tracking:
        print("(*** stands for your password: type the full URL)")
    return 0


class _GridProgress:
    """One bar per phase: pretraining episodes, then grid cells."""

    def __init__(self) -> None:
        self.bar: Any = None
        self.phase: str | None = None

    def __call__(self, phase: str, done: int, total: int) -> None:
        if phase != self.phase:
            self.close()
            unit, desc = ("episode", "pretraining") if phase == "pretrain" else ("cell", "cells")
            self.bar = tqdm(total=total, initial=done, unit=unit, desc=desc, dynamic_ncols=True)
            self.phase = phase
        self.bar.total = total
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _cmd_grid(args: argparse.Namespace, spec: Any) -> int:
    from studies.eqlm_grid import check_refine, run_grid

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
    uri = args.tracking_uri or spec.tracking_uri or default_tracking_uri(args.root)
    check_tracking_uri(uri, "--tracking-uri" if args.tracking_uri else f"{args.spec}: tracking_uri")
    check_ray_address(args.ray_address)
    bars = _GridProgress()
    try:
        result = run_grid(
            spec,
            uri,
            args.root,
            args.ray_address,
            bars,
            refine=args.refine,
            extra_seeds=extra_seeds,
        )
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
    print(f"HTML report:  lander report --experiment {name}{at} --out {root}/report")
    print(f"MLflow UI:    lander ui{at}")
    if args.refine is None:
        more = f"lander sweep {args.spec} --refine P,I --extra-seeds N{_root_option(root)}"
        print(f"more seeds:   {more}")
    return 0


def cmd_quickstart(args: argparse.Namespace) -> int:
    args.spec = bundled_spec("quickstart.toml")
    return cmd_sweep(args)


# ---------------------------------------------------------------------- export

_FIXED = ("trial", "state", "loss", "loss_mean", "loss_ci_low", "loss_ci_high")
_TAIL = ("hidden", "duration_s", "retry_of", "fail_reason", "mlflow_run_id")


def _state(t: Any) -> str:
    if t.state.name == "FAIL" and t.user_attrs.get("interrupted"):
        return "INTERRUPTED"
    return str(t.state.name)


def trials_frame(study_name: str, storage: str, include_all: bool = False) -> tuple[Any, Any]:
    """The study and its trials as a DataFrame with readable columns (read-only).

    Columns: ``trial``, ``state``, ``loss`` (the trial loss, upper end of the CI),
    ``loss_mean``, ``loss_ci_low``, ``loss_ci_high``, one column per hyperparameter,
    ``hidden``, ``duration_s``, ``retry_of``, ``fail_reason``, ``mlflow_run_id``.
    Only COMPLETE trials unless ``include_all``.

    Raises:
        StudyError: the storage does not exist, or has no such study (the message lists
            the studies it has).
    """
    import optuna
    import pandas as pd

    store = open_storage(storage, create=False)
    names = sorted(optuna.get_all_study_names(store))
    if study_name not in names:
        raise StudyError(
            f"study {study_name!r} is not in {mask_url(storage)}; studies there: "
            f"{', '.join(names) if names else '(none)'}"
        )
    study = optuna.load_study(study_name=study_name, storage=store)
    trials = study.get_trials(deepcopy=False)
    if not include_all:
        trials = [t for t in trials if t.state.name == "COMPLETE"]
    param_names: list[str] = []
    for t in trials:
        param_names += [k for k in t.params if k not in param_names]
    rows = []
    for t in trials:
        a = t.user_attrs
        row: dict[str, Any] = {
            "trial": t.number,
            "state": _state(t),
            "loss": t.value,
            **{k: a.get(k) for k in _FIXED[3:]},
        }
        for k in param_names:
            column = f"param.{k}" if k in _FIXED or k in _TAIL else k
            row[column] = t.params.get(k)
        duration = t.duration.total_seconds() if t.duration is not None else None
        row["hidden"] = "x".join(str(h) for h in a["hidden"]) if "hidden" in a else None
        row["duration_s"] = None if duration is None else round(duration, 1)
        row["retry_of"] = a.get("retry_of")
        row["fail_reason"] = a.get("fail_reason")
        row["mlflow_run_id"] = a.get("mlflow_run_id")
        rows.append(row)
    columns = [*_FIXED, *(f"param.{k}" if k in _FIXED + _TAIL else k for k in param_names), *_TAIL]
    frame = pd.DataFrame(rows, columns=columns)
    return study, frame.dropna(axis="columns", how="all").reset_index(drop=True)


def _html_page(frame: Any, title: str) -> str:
    table = frame.to_html(index=False, na_rep="", border=0, classes="trials")
    style = (
        "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse}"
        "th,td{padding:.25em .6em;border-bottom:1px solid #ccc;text-align:right}"
        "th{background:#f0f0f0}"
    )
    return (
        f'<!doctype html>\n<html><head><meta charset="utf-8"><title>{html.escape(title)}'
        f"</title><style>{style}</style></head>\n<body><h1>{html.escape(title)}</h1>\n"
        f"{table}\n</body></html>\n"
    )


def cmd_export(args: argparse.Namespace) -> int:
    fmt = args.format
    if fmt is None:
        suffix = args.out.suffix.lower() if args.out is not None else ""
        fmt = {".csv": "csv", ".html": "html", ".htm": "html"}.get(suffix, "md")
    storage = args.storage or default_storage(args.root)
    try:
        study, frame = trials_frame(args.study, storage, include_all=args.all)
    except StudyError as exc:
        if "no such" not in str(exc):
            raise
        raise StudyError(f"{'--storage' if args.storage else '--root'}: {exc}") from None
    complete = sum(t.state.name == "COMPLETE" for t in study.get_trials(deepcopy=False))
    if args.plot is not None and complete == 0:
        raise StudyError(f"--plot: study {args.study!r} has no complete trials to plot yet")
    which = "trials" if args.all else "complete trials"
    title = f"Study {args.study}: {len(frame)} {which}"
    if fmt == "csv":
        text = frame.to_csv(index=False)
    elif fmt == "html":
        text = _html_page(frame, title)
    else:
        text = frame.to_markdown(index=False) if len(frame) else f"({title})"
    if args.out is None:
        print(text)
    else:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(text if text.endswith("\n") else text + "\n")
        print(f"wrote {args.out} ({fmt}, {len(frame)} {which})")
    if args.plot is not None:
        from studies.plots import write_parallel_coordinates

        png, page = write_parallel_coordinates(study, args.plot)
        print(f"wrote {png} and {page} (parallel coordinates of {complete} complete trials)")
    return 0


# -------------------------------------------------------------------------- ui


def _port_free(number: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind(("127.0.0.1", number))
        except OSError as exc:
            raise ValueError(
                f"--port {number}: 127.0.0.1:{number} is not free ({exc.strerror}); "
                "pick another port"
            ) from None


def _open_existing_tracking(uri: str, what: str) -> Any:
    """``open_tracking(uri, create=False)`` with the option that gave ``uri`` in errors."""
    try:
        return open_tracking(uri, create=False)
    except StudyError as exc:
        raise StudyError(f"{what}: {exc}") from None


def cmd_ui(args: argparse.Namespace) -> int:
    from studies.serve import run_server

    uri = args.tracking_uri or default_tracking_uri(args.root)
    _open_existing_tracking(uri, "--tracking-uri" if args.tracking_uri else "--root")
    _port_free(args.port)
    url = f"http://127.0.0.1:{args.port}/{UI_LANDING}"
    print(f"MLflow UI on {url} (store {mask_url(uri)}); Ctrl-C stops it", flush=True)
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
        "--workers",
        str(args.workers),
    ]
    return run_server(cmd)


# ----------------------------------------------------------------- changed-env


def cmd_changed_env(args: argparse.Namespace) -> int:
    from studies.changed_env import changed_env_study, plot_figure_6_7, table_6_7
    from studies.eqlm_grid import GridSpec

    grid = read_spec(args.spec)
    if not isinstance(grid, GridSpec):
        raise SpecError(
            f"{args.spec}: kind = {grid.kind!r}; changed-env needs an eqlm-grid spec "
            "(kind = 'eqlm-grid')"
        )
    if args.pretrain >= grid.pretrain.runs:
        raise ValueError(
            f"--pretrain {args.pretrain}: grid {grid.name!r} has pretraining runs "
            f"0..{grid.pretrain.runs - 1}"
        )
    if args.init >= grid.inits:
        raise ValueError(
            f"--init {args.init}: grid {grid.name!r} has initialisations 0..{grid.inits - 1}"
        )
    uri = args.tracking_uri or grid.tracking_uri or default_tracking_uri(args.root)
    what = "--tracking-uri" if args.tracking_uri else f"{args.spec}: tracking_uri"
    _open_existing_tracking(uri, what if args.tracking_uri or grid.tracking_uri else "--root")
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
