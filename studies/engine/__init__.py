"""The study engine: one driver runs one study kind (see :mod:`studies.kind`).

:class:`Engine` owns the storages, the tracking store, the experiment and its artifact
rule, Ray, the driver lease, resume, progress and signals for every kind;
:class:`StudyDriver` is the engine over a TPE or grid study, :func:`run_sweep` runs one.
"""

from studies.engine.context import Context, Experiment, artifact_folder
from studies.engine.loop import Engine, SweepOptions
from studies.engine.ray_runtime import ensure_ray
from studies.engine.signals import SweepInterrupted
from studies.engine.study_driver import StudyDriver, run_sweep
from studies.errors import StudyError
from studies.kind import Progress
from studies.kinds.optuna_trials import SweepSummary
from studies.stores import default_storage, default_tracking_uri, open_storage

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
