"""Pruning a study's trials: the spec's ``[pruner]`` table as an Optuna pruner.

Learning-curve pruners (``median``, ``percentile``, ``successive-halving``,
``hyperband``) see a trial every ``report_every`` episodes: each seed task reports the
study's loss on its seeds' curves so far, and the driver scores the trial as it scores a
finished one (the upper end of the bootstrap interval over seeds) at step = episodes.
``wilcoxon`` compares seeds instead: seeds run in waves, and each finished seed's loss is
reported at step = its index. ``none`` (the default) prunes nothing, as the thesis did.

A pruner's own arguments sit beside ``type`` and ``report_every`` in the table; they are
checked against the pruner's signature and values when the spec is read (resources
within the trial's episodes, a reduction factor of at least 2, percentages in range).
Where a resource-based pruner is given no bounds, they are the spec's: ``min_resource`` =
``report_every`` episodes for both, and ``max_resource`` = ``episodes`` for ``hyperband``
(``successive-halving`` takes no maximum).
"""

from __future__ import annotations

import inspect
import warnings
from collections.abc import Callable, Mapping
from typing import Any

import optuna

PRUNERS: dict[str, Callable[..., optuna.pruners.BasePruner]] = {
    "median": optuna.pruners.MedianPruner,
    "percentile": optuna.pruners.PercentilePruner,
    "successive-halving": optuna.pruners.SuccessiveHalvingPruner,
    "hyperband": optuna.pruners.HyperbandPruner,
    "wilcoxon": optuna.pruners.WilcoxonPruner,
    "none": optuna.pruners.NopPruner,
}
"""The ``[pruner] type`` values and the Optuna pruner each builds."""
CURVE_PRUNERS = ("median", "percentile", "successive-halving", "hyperband")
"""Pruners that see learning curves (reports at step = episodes)."""


def pruner_arguments(kind: str) -> list[str]:
    """The arguments a pruner type takes beside ``type`` and ``report_every``."""
    return list(inspect.signature(PRUNERS[kind]).parameters)


def make_pruner(
    kind: str, arguments: Mapping[str, Any], report_every: int, episodes: int
) -> optuna.pruners.BasePruner:
    """The Optuna pruner of a ``[pruner]`` table.

    Raises:
        ValueError: an argument the pruner does not take, or a value it refuses (one line
            naming the argument and what is allowed).
    """
    allowed = pruner_arguments(kind)
    unknown = sorted(set(arguments) - set(allowed))
    if unknown:
        raise ValueError(
            f"pruner {kind!r} takes no argument {', '.join(map(repr, unknown))}; "
            f"allowed: {['type', 'report_every', *allowed]}"
        )
    for name, value in arguments.items():
        _check_type(kind, name, value)
    missing = [n for n in _required(kind) if n not in arguments]
    if missing:
        needed = _range_text(kind, missing[0], episodes)
        raise ValueError(f"pruner {kind!r} needs {missing[0]}; allowed: {needed}")
    args = dict(arguments)
    if kind == "hyperband":
        args.setdefault("min_resource", report_every)
        args.setdefault("max_resource", episodes)
    if kind == "successive-halving":
        args.setdefault("min_resource", report_every)
    _check_ranges(kind, args, episodes)
    try:
        with warnings.catch_warnings():  # WilcoxonPruner is marked experimental in Optuna 4
            warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
            return PRUNERS[kind](**args)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"pruner {kind!r}: {exc}") from None


def _required(kind: str) -> list[str]:
    """The arguments of a pruner that have no default (``percentile``'s ``percentile``)."""
    parameters = inspect.signature(PRUNERS[kind]).parameters.values()
    return [p.name for p in parameters if p.default is inspect.Parameter.empty]


_AT_LEAST = {
    "reduction_factor": 2,
    "interval_steps": 1,
    "n_min_trials": 1,
    "n_startup_trials": 0,
    "n_warmup_steps": 0,
    "min_early_stopping_rate": 0,
    "bootstrap_count": 0,
    "n_startup_steps": 0,
}
"""The least value of each integer argument: below it Optuna either refuses it only when
it first prunes (mid-sweep, with ZeroDivisionError for a reduction factor of 1) or never
prunes."""
_BETWEEN = {"percentile": (0.0, 100.0), "p_threshold": (0.0, 1.0)}


def _range_text(kind: str, name: str, episodes: int, low_resource: int = 1) -> str:
    if name in _AT_LEAST:
        return f"an integer >= {_AT_LEAST[name]}"
    if name in _BETWEEN:
        low, high = _BETWEEN[name]
        return f"a number in [{low:g}, {high:g}]"
    if name in ("min_resource", "max_resource"):
        annotation = str(inspect.signature(PRUNERS[kind]).parameters[name].annotation)
        auto = ", or 'auto'" if "str" in annotation else ""
        return f"an integer in [{low_resource}, {episodes}] (the episodes){auto}"
    return "see Optuna's documentation of the pruner"


def _check_ranges(kind: str, args: Mapping[str, Any], episodes: int) -> None:
    """Refuse values a pruner cannot use, before the sweep starts: Optuna checks some only
    when it first prunes, and a resource beyond the trial's episodes never prunes."""

    def refuse(name: str, low_resource: int = 1) -> None:
        allowed = _range_text(kind, name, episodes, low_resource)
        raise ValueError(f"pruner {kind!r}: {name} = {args[name]!r}; allowed: {allowed}")

    for name, least in _AT_LEAST.items():
        if name in args and args[name] < least:
            refuse(name)
    for name, (bottom, top) in _BETWEEN.items():
        if name in args and not bottom <= args[name] <= top:
            refuse(name)
    first = args.get("min_resource")
    if isinstance(first, int) and not 1 <= first <= episodes:
        refuse("min_resource")
    last = args.get("max_resource")
    floor = first if isinstance(first, int) else 1
    if isinstance(last, int) and not floor <= last <= episodes:
        refuse("max_resource", floor)


def _check_type(kind: str, name: str, value: Any) -> None:
    """Refuse a value of the wrong type for a pruner argument: Optuna checks some only when
    it first prunes, in the middle of a sweep."""
    annotation = inspect.signature(PRUNERS[kind]).parameters[name].annotation
    text = annotation.__name__ if isinstance(annotation, type) else str(annotation)
    allowed = [t.strip() for t in text.replace("'", "").split("|")]
    is_number = isinstance(value, int | float) and not isinstance(value, bool)
    ok = (
        ("int" in allowed and isinstance(value, int) and not isinstance(value, bool))
        or ("float" in allowed and is_number)
        or ("str" in allowed and value == "auto")
        or ("bool" in allowed and isinstance(value, bool))
    )
    if not ok:
        words = {"int": "an integer", "float": "a number", "str": "'auto'", "bool": "true/false"}
        expected = " or ".join(words.get(t, t) for t in allowed)
        raise ValueError(f"{name} = {value!r} is not {expected}; allowed: {expected}")


__all__ = ["CURVE_PRUNERS", "PRUNERS", "make_pruner", "pruner_arguments"]
