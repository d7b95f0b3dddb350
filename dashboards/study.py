"""The Optuna study behind an experiment's trial runs, read-only, and what it can show.

The study is found from the trial runs' tags (``lander.study``, and the masked
``lander.optuna_storage``, whose password only the user supplies), never from training
code.
"""

from __future__ import annotations

import warnings
from typing import Any

from lander.vocabulary import TAG_OPTUNA_STORAGE, TAG_STUDY
from studies.errors import StudyError
from studies.stores import mask_url, open_storage, with_credentials


def study_storage(tag: str | None, storage: str | None) -> str | None:
    """The Optuna storage to read: a masked tag gets the user's credentials
    (:func:`studies.stores.with_credentials`), else ``storage`` (``--storage``) wins over
    the tag. A password in a tag is never used: the tag is masked first."""
    if tag is not None:
        masked = mask_url(tag)
        if "***" in masked:
            return str(with_credentials(masked, storage))
        return storage or masked
    return storage


def load_study(trials: list[Any], storage: str | None, experiment: str) -> Any:
    """The Optuna study of the trial runs (None when there is none to read).

    The study is the runs' ``lander.study`` tag (else the experiment's name), in the
    storage of :func:`study_storage`.

    Raises:
        StudyError: the storage is missing, cannot be opened, or lacks the study (one line).
    """
    tags = {r.data.tags.get(TAG_OPTUNA_STORAGE) for r in trials} - {None}
    names = {r.data.tags.get(TAG_STUDY) for r in trials} - {None} or {experiment}
    if len(names) != 1 or (not tags and storage is None):
        return None
    url = study_storage(sorted(tags)[0] if tags else None, storage)
    if url is None:
        return None
    import optuna

    name = names.pop()
    try:
        opened = open_storage(url, create=False)
    except StudyError as exc:
        raise StudyError(f"{exc} (give the study's storage with --storage)") from None
    if name not in {s.study_name for s in optuna.get_all_study_summaries(opened)}:
        raise StudyError(
            f"study {name!r} is not in {mask_url(url)} (give its storage with --storage)"
        )
    return optuna.load_study(study_name=name, storage=opened)


def plottable(study: Any) -> bool:
    """Whether the study has two complete trials with parameters to plot."""
    import optuna

    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    return len(complete) >= 2 and bool(complete[0].params)


def importances(study: Any) -> dict[str, float]:
    """Optuna's fANOVA importance of each searched parameter ({} when it cannot tell)."""
    import optuna

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return dict(optuna.importance.get_param_importances(study))
        except Exception:  # fANOVA needs spread in the values
            return {}


__all__ = ["importances", "load_study", "plottable", "study_storage"]
