"""The study engine: one driver runs one study kind (see :mod:`studies.kind`).

:class:`Engine` owns the storages, the tracking store, the experiment and its artifact
rule, Ray, the driver lease, resume, progress and signals for every kind;
:class:`StudyDriver` is the engine over a TPE or grid study, :func:`run_sweep` runs one.

The names below load with the module that defines them, on first use: a worker that
needs only :mod:`studies.engine.context` does not import the driver (whose study kinds
import the workers' own modules back).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from studies.engine.context import Context, Experiment, artifact_folder
    from studies.engine.loop import Engine, SweepOptions
    from studies.engine.ray_runtime import ensure_ray
    from studies.engine.signals import SweepInterrupted
    from studies.engine.study_driver import StudyDriver, run_sweep
    from studies.errors import StudyError
    from studies.kind import Progress
    from studies.kinds.optuna_trials import SweepSummary
    from studies.stores import default_storage, default_tracking_uri, open_storage

_HOMES = {
    "Context": "studies.engine.context",
    "Experiment": "studies.engine.context",
    "artifact_folder": "studies.engine.context",
    "Engine": "studies.engine.loop",
    "SweepOptions": "studies.engine.loop",
    "ensure_ray": "studies.engine.ray_runtime",
    "SweepInterrupted": "studies.engine.signals",
    "StudyDriver": "studies.engine.study_driver",
    "run_sweep": "studies.engine.study_driver",
    "StudyError": "studies.errors",
    "Progress": "studies.kind",
    "SweepSummary": "studies.kinds.optuna_trials",
    "default_storage": "studies.stores",
    "default_tracking_uri": "studies.stores",
    "open_storage": "studies.stores",
}


def __getattr__(name: str) -> Any:
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module 'studies.engine' has no attribute {name!r}")
    return getattr(importlib.import_module(home), name)


__all__ = [
    "Context",
    "Engine",
    "Experiment",
    "Progress",
    "StudyDriver",
    "StudyError",
    "SweepInterrupted",
    "SweepOptions",
    "SweepSummary",
    "artifact_folder",
    "default_storage",
    "default_tracking_uri",
    "ensure_ray",
    "open_storage",
    "run_sweep",
]
