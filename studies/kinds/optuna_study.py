"""The Optuna study of a TPE or grid spec: load or create it, its sampler, its asks.

A stored study is loaded with a sampler seeded afresh for the number of trials it holds
(:func:`sampler_seed`), checked against the spec's fingerprint (a changed spec is
refused, naming what changed) and against a live driver's lease. Asking skips
configurations that already ran, unless the spec allows repeats.
"""

from __future__ import annotations

import itertools
import warnings
from typing import Any

import numpy as np
import optuna
from optuna.trial import FrozenTrial, TrialState

from studies.driver_lease import check_free
from studies.errors import StudyError
from studies.spec import StudySpec, boundary_points
from studies.stores import mask_url

#: How often a trial is asked again when the sampler proposes a finished configuration.
MAX_REASKS = 10
FINGERPRINT_ATTR = "lander_fingerprint"


def check_demonstrations(spec: StudySpec) -> None:
    """The spec's demonstration file exists and fits the environment its trials train in,
    before any work: a file that does not fit would fail every trial of the study."""
    if spec.demos is None:
        return
    from lander.demo_file import DemoFileError, load_for

    field = f"spec {spec.name!r}: demos = {spec.demos!r}"
    try:
        demos = load_for(spec.demos, spec.configs({})[1])
    except DemoFileError as exc:
        raise StudyError(f"{field}: {exc}") from None
    where = "grid" if spec.kind == "grid" else "search_space"
    for name, value, params in boundary_points(spec):
        try:
            demos.check_compatible(spec.configs(params)[1])
        except DemoFileError as exc:
            raise StudyError(f"{field}: {where}.{name} = {value!r}: {exc}") from None


def sampler_seed(spec_seed: int, n_trials_stored: int) -> int:
    """The sampler's seed for a driver that finds ``n_trials_stored`` trials in the study.

    A fresh seed per resume, so that a resumed study does not replay the start-up draws
    of the first run; the same on every rerun from the same state (deterministic).
    """
    state = np.random.SeedSequence([spec_seed, n_trials_stored]).generate_state(1)
    return int(state[0])


def changed_settings(stored: dict[str, Any], now: dict[str, Any], prefix: str = "") -> list[str]:
    """The dotted names of the settings that differ between two fingerprints (a table's
    own keys where both hold it as a table: ``pbt.population``, not ``pbt``)."""
    out = []
    for key in sorted(set(stored) | set(now)):
        a, b = stored.get(key), now.get(key)
        if a == b:
            continue
        if isinstance(a, dict) and isinstance(b, dict):
            out += changed_settings(a, b, f"{prefix}{key}.")
        else:
            out.append(f"{prefix}{key}")
    return out


def make_sampler(spec: StudySpec, n_trials_stored: int = 0) -> optuna.samplers.BaseSampler:
    if spec.kind == "grid":
        return optuna.samplers.GridSampler(dict(spec.grid), seed=spec.sampler.seed)
    s = spec.sampler
    return optuna.samplers.TPESampler(
        seed=sampler_seed(s.seed, n_trials_stored),
        multivariate=s.multivariate,
        constant_liar=s.constant_liar,
        n_startup_trials=s.n_startup_trials,
    )


def suggest(trial: optuna.Trial, spec: StudySpec) -> dict[str, Any]:
    """Ask for every parameter of the spec (define-by-run)."""
    if spec.kind == "grid":
        return {name: trial.suggest_categorical(name, values) for name, values in spec.grid.items()}
    from agents.search_space import suggest as suggest_space

    return suggest_space(trial, spec.search_space_in_effect())


def _set_metric_name(study: optuna.Study, name: str) -> None:
    """Name the objective (the dashboard shows it instead of "Objective 0")."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        study.set_metric_names([name])


def load_study(spec: StudySpec, storage: Any, storage_url: str) -> optuna.Study:
    """The spec's study in ``storage``, created if new; refuses a changed spec or a study
    a live driver holds (StudyError, one line), before anything is written."""
    names = {s.study_name for s in optuna.get_all_study_summaries(storage)}
    fingerprint = spec.fingerprint()
    metric = f"loss_{spec.loss}_ci_high"
    if spec.name not in names:
        verbosity = optuna.logging.get_verbosity()
        optuna.logging.set_verbosity(optuna.logging.WARNING)  # no "A new study created" line
        try:
            study = optuna.create_study(
                study_name=spec.name,
                storage=storage,
                sampler=make_sampler(spec),
                pruner=spec.make_pruner(),
                direction="minimize",
            )
        finally:
            optuna.logging.set_verbosity(verbosity)
        _set_metric_name(study, metric)
        study.set_user_attr(FINGERPRINT_ATTR, fingerprint)
        study.set_user_attr("seeds", spec.seed_list)
        return study
    stored_trials = len(
        optuna.load_study(study_name=spec.name, storage=storage).get_trials(deepcopy=False)
    )
    study = optuna.load_study(
        study_name=spec.name,
        storage=storage,
        sampler=make_sampler(spec, stored_trials),
        pruner=spec.make_pruner(),
    )
    check_free(study)  # before anything is written
    stored = study.user_attrs.get(FINGERPRINT_ATTR)
    if isinstance(stored, dict):
        # A study stored by an older version lacks some keys: compare those it has.
        diff = changed_settings(
            {k: v for k, v in stored.items() if k in fingerprint},
            {k: fingerprint[k] for k in stored if k in fingerprint},
        )
        if diff:
            raise StudyError(
                f"study {spec.name!r} in {mask_url(storage_url)} was created with other "
                f"settings ({', '.join(diff)}); rename the study or restore its spec"
            )
        if set(fingerprint) - set(stored):
            study.set_user_attr(FINGERPRINT_ATTR, {**fingerprint, **stored})
    if study.metric_names is None:
        _set_metric_name(study, metric)
    return study


def tell(study: optuna.Study, trial: optuna.Trial | int, **kwargs: Any) -> FrozenTrial:
    """``study.tell`` outside ``optimize``: GridSampler's ``study.stop()`` on an exhausted
    grid raises there, after the result has been stored (Optuna's ``_tell`` stores it in a
    ``finally``), so that one error is expected and ignored."""
    number = trial if isinstance(trial, int) else trial.number
    try:
        return study.tell(trial, **kwargs)
    except RuntimeError as exc:
        if "Study.stop" not in str(exc):
            raise
    return study.get_trials(deepcopy=False)[number]


def counted(trials: list[FrozenTrial]) -> list[FrozenTrial]:
    """Trials that count: complete, pruned, or failed for a reason of their own (not
    interrupted, not a re-asked duplicate configuration)."""
    return [
        t
        for t in trials
        if t.state in (TrialState.COMPLETE, TrialState.PRUNED)
        or (
            t.state == TrialState.FAIL
            and not t.user_attrs.get("interrupted")
            and "duplicate_of" not in t.user_attrs
        )
    ]


def _key(params: dict[str, Any]) -> str:
    return repr(sorted(params.items()))


def _grid_size(grid: dict[str, list[Any]]) -> int:
    names = list(grid)
    points = [dict(zip(names, v, strict=True)) for v in itertools.product(*grid.values())]
    return len({_key(p) for p in points})


def grid_done(study: optuna.Study, spec: StudySpec, live_running: bool = True) -> str | None:
    """Why a grid study has nothing left (every point ran or is running), or None.

    ``live_running=False`` before a driver starts: its RUNNING trials are then those of a
    killed driver (the lease says none is alive), to be re-run, so they do not count.
    """
    if spec.kind != "grid" or spec.sampler.allow_repeats:
        return None
    trials = study.get_trials(deepcopy=False)
    running = [t for t in trials if t.state == TrialState.RUNNING] if live_running else []
    size = _grid_size(spec.grid)
    seen = {_key(t.params) for t in counted(trials) + running}
    return f"all {size} points of the grid have been run" if len(seen) >= size else None


def ask_new(study: optuna.Study, spec: StudySpec) -> tuple[optuna.Trial, dict[str, Any]] | str:
    """A trial with a configuration not run before (unless repeats are allowed), or why
    there is none: a grid whose every point ran, or a sampler that proposed only finished
    configurations :data:`MAX_REASKS` + 1 times in a row (each such ask is failed and
    marked ``duplicate_of``)."""
    repeats = spec.sampler.allow_repeats
    seen: dict[str, int] = {}
    if not repeats:
        trials = study.get_trials(deepcopy=False)
        running = [t for t in trials if t.state == TrialState.RUNNING]
        seen = {_key(t.params): t.number for t in counted(trials) + running}
    done = grid_done(study, spec)
    if done is not None:
        return done
    for _ in range(MAX_REASKS + 1):
        trial = study.ask()
        params = suggest(trial, spec)
        first = seen.get(_key(trial.params))
        if first is None:
            return trial, params
        trial.set_user_attr("duplicate_of", first)
        tell(study, trial, state=TrialState.FAIL)
    return (
        f"the sampler proposed only configurations already run ({MAX_REASKS + 1} times in "
        "a row); the search space looks exhausted (set [sampler] allow_repeats = true to "
        "run configurations again)"
    )


__all__ = [
    "MAX_REASKS",
    "ask_new",
    "counted",
    "grid_done",
    "load_study",
    "make_sampler",
    "sampler_seed",
    "suggest",
    "tell",
]
