"""The trials table of a stored study, read without changing the storage.

``lander export`` writes it; its columns are readable names, one per hyperparameter.
"""

from __future__ import annotations

from typing import Any

from studies.errors import StudyError
from studies.stores import mask_url, open_storage

_FIXED = ("trial", "state", "loss", "loss_mean", "loss_ci_low", "loss_ci_high")
_TAIL = ("hidden", "duration_s", "retry_of", "fail_reason", "mlflow_run_id")


def _state(t: Any) -> str:
    if t.state.name == "FAIL" and t.user_attrs.get("interrupted"):
        return "INTERRUPTED"
    return str(t.state.name)


def load_stored_study(study_name: str, storage: str) -> Any:
    """An existing study of an existing storage, opened without creating either.

    Raises:
        StudyError: the storage does not exist, or has no such study (the message lists
            the studies it has).
    """
    import optuna

    store = open_storage(storage, create=False)
    names = sorted(optuna.get_all_study_names(store))
    if study_name not in names:
        raise StudyError(
            f"study {study_name!r} is not in {mask_url(storage)}; studies there: "
            f"{', '.join(names) if names else '(none)'}"
        )
    return optuna.load_study(study_name=study_name, storage=store)


def load_trial_study(study_name: str, storage: str, use: str) -> Any:
    """:func:`load_stored_study` for a command that reads Optuna trials (``use``: what it
    does with them, e.g. ``"export"``).

    Raises:
        StudyError: as :func:`load_stored_study`, and for a population (``kind = "pbt"``),
            whose members are Tune trials recorded in MLflow: its Optuna study holds none.
    """
    from studies.kinds.optuna_study import FINGERPRINT_ATTR

    study = load_stored_study(study_name, storage)
    fingerprint = study.user_attrs.get(FINGERPRINT_ATTR)
    if isinstance(fingerprint, dict) and fingerprint.get("kind") == "pbt":
        raise StudyError(
            f"study {study_name!r} is a population (kind = 'pbt'): its members are Tune "
            f"trials recorded in MLflow, not Optuna trials to {use}; see them with "
            f"`lander report --experiment {study_name}` or `lander ui`"
        )
    return study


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
    import pandas as pd

    study = load_trial_study(study_name, storage, "export")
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


__all__ = ["load_stored_study", "load_trial_study", "trials_frame"]
