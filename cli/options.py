"""The options several commands share, each defined once as an argparse parent parser.

``--root``, ``--storage``, ``--tracking-uri``, ``--ray-address``, ``--threads`` and
``--device`` have one name, type and default each, here. A command lists the ones it takes in
``sub.add_parser(..., parents=[...])``, so a command can only read a shared option it
defines. The help text may say what the default means for that command.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from cli.args import positive_int, root_folder
from studies.errors import StudyError
from studies.stores import default_tracking_uri, open_tracking

DEFAULT_ROOT = Path("runs")
"""Where the default storages live (``ROOT/optuna.db``, ``ROOT/mlflow.db``)."""


def _parent() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def root(help: str | None = None) -> argparse.ArgumentParser:
    """``--root ROOT``: the folder of the default storages (default ``runs``)."""
    p = _parent()
    p.add_argument(
        "--root",
        type=root_folder,
        default=DEFAULT_ROOT,
        help=help
        or "folder of the default stores ROOT/optuna.db and ROOT/mlflow.db (default: runs)",
    )
    return p


def storage(help: str | None) -> argparse.ArgumentParser:
    """``--storage URL``: an Optuna storage (default: decided by the command)."""
    p = _parent()
    p.add_argument("--storage", default=None, help=help)
    return p


TRACKING_ENV = "MLFLOW_TRACKING_URI"
"""MLflow's own variable for its tracking store, read as MLflow's tools read it."""


def tracking_uri(help: str | None = None) -> argparse.ArgumentParser:
    """``--tracking-uri URI``: an MLflow tracking store (default: :func:`chosen_tracking`)."""
    p = _parent()
    p.add_argument(
        "--tracking-uri",
        default=None,
        help=help
        or f"MLflow tracking URI (default: {TRACKING_ENV}, else sqlite:////ABS/ROOT/mlflow.db)",
    )
    return p


def chosen_tracking(
    args: argparse.Namespace, spec_uri: str | None = None, spec: object = None
) -> tuple[str, str]:
    """The tracking store a command uses, and what named it (for its errors): a typed
    ``--tracking-uri``, else the spec's own ``tracking_uri``, else ``MLFLOW_TRACKING_URI``,
    else the store under ``--root``."""
    if args.tracking_uri:
        return str(args.tracking_uri), "--tracking-uri"
    if spec_uri:
        return str(spec_uri), f"{spec}: tracking_uri"
    env = os.environ.get(TRACKING_ENV, "").strip()
    if env:
        return env, TRACKING_ENV
    return default_tracking_uri(args.root), "--root"


class _Typed(argparse.Action):
    """Stores the value and notes that it was typed (``ray_address_typed``), since its
    default may come from the environment."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option: Any = None) -> None:
        if values == "":  # typed empty; an empty RAY_ADDRESS means unset, as Ray reads it
            raise argparse.ArgumentError(
                self, "'' is empty; allowed: HOST:PORT, ray://HOST:PORT, auto or local"
            )
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_typed", True)


def ray_address() -> argparse.ArgumentParser:
    """``--ray-address HOST:PORT``: a Ray cluster to join (default ``RAY_ADDRESS``)."""
    p = _parent()
    p.add_argument(
        "--ray-address",
        action=_Typed,
        default=os.environ.get("RAY_ADDRESS"),
        help="join a Ray cluster, HOST:PORT (default: RAY_ADDRESS, else a local Ray)",
    )
    return p


def threads() -> argparse.ArgumentParser:
    """``--threads N``: torch threads of this process (default 1)."""
    p = _parent()
    p.add_argument("--threads", type=positive_int, default=1, help="torch threads (>= 1)")
    return p


DEVICES = ("cpu", "cuda", "mps")
"""The values of ``--device``."""


def available_devices() -> list[str]:
    """The devices of :data:`DEVICES` this machine can train on."""
    import torch  # only when --device is parsed

    found = ["cpu"]
    if torch.cuda.is_available():
        found.append("cuda")
    if torch.backends.mps.is_available():
        found.append("mps")
    return found


def _device(text: str) -> str:
    if text not in DEVICES:
        raise argparse.ArgumentTypeError(f"{text!r} is not a device; allowed: {', '.join(DEVICES)}")
    if text == "cpu":  # every machine has one; asking torch would import it at every parse
        return text
    here = available_devices()
    if text not in here:
        raise argparse.ArgumentTypeError(
            f"{text} is not available on this machine (it has: {', '.join(here)})"
        )
    return text


def device() -> argparse.ArgumentParser:
    """``--device cpu|cuda|mps``: where the networks train (default cpu)."""
    p = _parent()
    p.add_argument(
        "--device",
        type=_device,
        default="cpu",
        metavar="{" + ",".join(DEVICES) + "}",
        help="where the DQN networks, optimiser and replay memory live; the environments "
        "run on the CPU (default: cpu, the only device whose numbers are reproducible "
        "bit for bit)",
    )
    return p


def open_existing_tracking(uri: str, option: str) -> Any:
    """The MLflow client of an existing store; errors name ``option``, which gave ``uri``."""
    try:
        return open_tracking(uri, create=False)
    except StudyError as exc:
        raise StudyError(f"{option}: {exc}") from None


__all__ = [
    "DEFAULT_ROOT",
    "DEVICES",
    "TRACKING_ENV",
    "available_devices",
    "chosen_tracking",
    "device",
    "open_existing_tracking",
    "ray_address",
    "root",
    "storage",
    "threads",
    "tracking_uri",
]
