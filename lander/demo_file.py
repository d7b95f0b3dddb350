"""The demonstration file: transitions rolled out in this environment, plus metadata.

One ``.npz`` (no pickles) holding ``obs``, ``action``, ``reward``, ``next_obs`` and
``terminated`` arrays and a JSON ``metadata`` string with the env config, observation type
and action table, so that a consumer can refuse a file made for another environment.
"""

from __future__ import annotations

import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from lander.actions import ActionSet
from lander.config import EnvConfig

FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


class DemoFileError(ValueError):
    """A demonstration file that cannot be read or does not match the environment."""


@dataclass
class Demonstrations:
    obs: NDArray[np.float32]
    action: NDArray[np.int64]
    reward: NDArray[np.float64]
    next_obs: NDArray[np.float32]
    terminated: NDArray[np.bool_]
    metadata: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.obs.shape[0])

    def check_compatible(self, config: EnvConfig) -> None:
        """Raise :class:`DemoFileError` unless these transitions fit ``config``'s spaces."""
        source = self.metadata.get("source", "demonstration file")
        if self.obs.shape[1] != config.obs_dim or self.metadata.get("observation") not in (
            None,
            config.observation,
        ):
            raise DemoFileError(
                f"{source}: observations are {self.metadata.get('observation')!r} with "
                f"{self.obs.shape[1]} components, the environment's are "
                f"{config.observation!r} with {config.obs_dim}"
            )
        table = np.asarray(self.metadata.get("action_thrust_n", []), dtype=np.float64)
        ours = ActionSet.from_config(config).thrust_n
        if len(self) and (self.action.min() < 0 or self.action.max() >= ours.shape[0]):
            raise DemoFileError(
                f"{source}: its actions run from {self.action.min()} to {self.action.max()}; "
                f"allowed: 0 to {ours.shape[0] - 1}, the environment's {ours.shape[0]} actions"
            )
        if table.shape != ours.shape or not np.allclose(table, ours, rtol=1e-9, atol=1e-6):
            made = self.metadata.get("env_config", {})
            theirs = ", ".join(
                f"{k}={made[k]}"
                for k in ("scenario", "tmax_xy_n", "tz_max_n", "n_levels")
                if k in made
            )
            raise DemoFileError(
                f"{source}: its action table ({table.shape[0]} actions"
                + (f", {theirs}" if theirs else "")
                + f") differs from the environment's ({ours.shape[0]} actions, "
                f"tmax_xy_n={config.tmax_xy_n}, tz_max_n={config.tz_max_n}, "
                f"n_levels={config.n_levels})"
                + "; allowed: the thrusts the file was made with (`lander demos` makes "
                f"chapter 5's: scenario {made.get('scenario', 'demonstrations')!r})"
            )


def metadata_for(config: EnvConfig) -> dict[str, Any]:
    """The metadata that ties transitions to an environment's spaces."""
    return {
        "env_config": config.to_dict(),
        "observation": config.observation,
        "action_thrust_n": ActionSet.from_config(config).thrust_n.tolist(),
    }


def save_demonstrations(
    path: str | Path, demos: Demonstrations, config: EnvConfig, extra: dict[str, Any] | None = None
) -> Path:
    """Write demonstrations with the metadata that :meth:`check_compatible` reads."""
    path = Path(path)
    metadata = {**(extra or {}), **metadata_for(config), "n_transitions": len(demos)}
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as f:
        np.savez_compressed(
            f,
            metadata=np.array(json.dumps(metadata)),
            **{name: getattr(demos, name) for name in FIELDS},
        )
    return path


def load_demonstrations(path: str | Path) -> Demonstrations:
    """Read a file written by :func:`save_demonstrations` (never unpickles)."""
    path = Path(path)
    if path.is_dir():
        raise DemoFileError(f"demonstration file {str(path)!r} is a folder")
    if not path.is_file():
        raise DemoFileError(
            f"demonstration file {str(path)!r} does not exist (make one with `lander demos`)"
        )
    if not zipfile.is_zipfile(path):
        why = "empty" if path.stat().st_size == 0 else "not an .npz archive"
        raise DemoFileError(f"{path}: not a demonstration file ({why}; `lander demos` writes one)")
    try:
        with np.load(path, allow_pickle=False) as data:
            missing = [name for name in (*FIELDS, "metadata") if name not in data.files]
            if missing:
                raise DemoFileError(
                    f"{path}: not a demonstration file (no {', '.join(missing)} array; "
                    "`lander demos` writes one)"
                )
            arrays = {name: data[name] for name in FIELDS}
            metadata = json.loads(str(data["metadata"]))
    except DemoFileError:
        raise
    except (ValueError, OSError, EOFError) as exc:  # an archive with unreadable contents
        why = (
            "it holds pickled objects, which are never loaded"
            if "pickle" in str(exc)
            else "unreadable"
        )
        raise DemoFileError(
            f"{path}: not a demonstration file ({why}; `lander demos` writes one)"
        ) from exc
    n = arrays["obs"].shape[0]
    if n == 0 or any(a.shape[0] != n for a in arrays.values()):
        raise DemoFileError(f"{path}: arrays are empty or of different lengths")
    for name in ("obs", "reward", "next_obs"):
        if not np.isfinite(arrays[name]).all():
            raise DemoFileError(f"{path}: its {name} array holds NaN or infinite values")
    metadata["source"] = str(path)
    return Demonstrations(
        obs=arrays["obs"].astype(np.float32),
        action=arrays["action"].astype(np.int64),
        reward=arrays["reward"].astype(np.float64),
        next_obs=arrays["next_obs"].astype(np.float32),
        terminated=arrays["terminated"].astype(np.bool_),
        metadata=metadata,
    )


def load_for(path: str | Path, config: EnvConfig) -> Demonstrations:
    """The demonstrations in ``path``, refused (:class:`DemoFileError`) unless they exist,
    read as a demonstration file and fit ``config``'s spaces."""
    demos = load_demonstrations(path)
    demos.check_compatible(config)
    return demos


__all__ = [
    "DemoFileError",
    "Demonstrations",
    "load_demonstrations",
    "load_for",
    "metadata_for",
    "save_demonstrations",
]
