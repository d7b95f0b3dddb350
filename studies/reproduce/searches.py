"""Tables 4.3 and 4.6: the hyperparameters chapter 4's TPE searches chose, searched again.

Each of the two losses (area, Eq. 4.19; final reward, Eq. 4.20) runs its bundled TPE spec
(``studies/specs/ch4-<state>-<loss>.toml``) at the scale's size through the engine. The
trial with the lowest study loss (the upper end of the bootstrap interval over its seeds)
is the search's choice; its configuration is then trained again on the same seeds as a
one-point grid, and every seed tested greedily, as the thesis tested its chosen sets
(Tables 4.4 and 4.7). The section shows the chosen values beside the thesis's, then the
chosen agents' tests beside the thesis's agents.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from studies.reproduce.catalogue import CATALOGUE, study_name
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.selection import RULES
from studies.reproduce.table import Measured, format_thesis, format_value
from studies.reproduce.thesis import HyperparameterTable, thesis_data
from studies.reproduce.training import (
    CHECKPOINT_EVERY_STEPS,
    column_rows,
    kept_schedule,
    read_trials,
)
from studies.validation import seeds_text

FIELDS = (
    "hidden",
    "lr",
    "target_sync_steps",
    "eps_start",
    "eps_decay_episodes",
    "gamma",
    "batch_size",
    "tmax_xy_n",
)
"""The rows of Tables 4.3 and 4.6, in the thesis's order."""


@dataclass(frozen=True)
class Search:
    """One search of a hyperparameter table."""

    key: str
    """The thesis's set (``area-optimised``, ``raw-reward``: a preset name)."""
    spec: str
    """The bundled TPE spec that runs it."""
    column: str
    """The column of the test table its agents sit in."""
    loss: str
    """``area`` or ``reward``: the loss the search minimises and the seed rule."""


SEARCHES: dict[str, tuple[str, tuple[Search, ...]]] = {
    "4.3": (
        "4.4",
        (
            Search("area-optimised", "ch4-shaped-area.toml", "area-optimised", "area"),
            Search("reward-optimised", "ch4-shaped-reward.toml", "reward-optimised", "reward"),
        ),
    ),
    "4.6": (
        "4.7",
        (
            Search("raw-area", "ch4-raw-area.toml", "area-optimised", "area"),
            Search("raw-reward", "ch4-raw-reward.toml", "reward-optimised", "reward"),
        ),
    ),
}
"""Hyperparameter table -> (the test table of its agents, its searches)."""


def _options(context: RunContext) -> Any:
    from studies.engine import SweepOptions
    from studies.stores import default_storage, default_tracking_uri

    root = context.stores
    root.mkdir(parents=True, exist_ok=True)
    return SweepOptions(
        storage=default_storage(root),
        tracking_uri=default_tracking_uri(root),
        ray_address=context.ray_address,
        root=root,
    )


def _run(context: RunContext, spec_data: dict[str, Any], source: str, stage: str) -> Any:
    """Run (or resume) one spec in the scale's stores, its bars named ``stage``; the
    study's spec back."""
    from studies.engine import StudyDriver
    from studies.spec import parse_spec

    spec = parse_spec(spec_data, source)
    driver = StudyDriver(spec, _options(context))
    if not driver.trials.nothing_to_run():
        driver.run(context.staged(stage))
    return spec


def search_spec(result_id: str, search: Search, scale: str) -> dict[str, Any]:
    """The bundled TPE spec of ``search`` at the size of ``scale``, without tests."""
    from studies.spec import read_toml
    from studies.spec_files import bundled_spec

    work = CATALOGUE[result_id].work[scale][0]  # type: ignore[index]
    data = read_toml(bundled_spec(search.spec))
    seeds = work.count("seeds")
    data.update(
        name=study_name(result_id, search.key, scale),
        n_trials=work.count("trials"),
        seeds=seeds,
        episodes=work.count("episodes"),
        test_episodes=0,
        parallel={
            "trials_in_flight": 2,
            "seeds_per_task": min(seeds, 8),
            "threads_per_task": 1,
            "checkpoint_every_steps": CHECKPOINT_EVERY_STEPS,
        },
    )
    # Random start-up trials: the spec's 10, or half the trials where there are fewer than
    # 20, so that TPE chooses the rest (at smoke scale one random trial, one TPE's).
    sampler = dict(data.get("sampler", {}))
    sampler["n_startup_trials"] = min(
        int(sampler.get("n_startup_trials", 10)), max(1, work.count("trials") // 2)
    )
    data["sampler"] = sampler
    full = CATALOGUE[result_id].work["full"][0].count("episodes")
    space = dict(data.get("search_space", {}))
    if "eps_decay_episodes" in space and work.count("episodes") < full:
        space["eps_decay_episodes"] = kept_range(
            dict(space["eps_decay_episodes"]), work.count("episodes"), full
        )
        data["search_space"] = space
    return data


def kept_range(param: dict[str, Any], episodes: int, full_episodes: int) -> dict[str, Any]:
    """An integer search range of N_eps (Eq. 2.11) cut as a scale cuts the episodes, so
    that the searched schedules keep their shapes: each ends at the same fraction of the
    run as at the thesis's budget (:func:`~studies.reproduce.training.kept_schedule`)."""
    low = kept_schedule(int(param["low"]), episodes, full_episodes)
    step = kept_schedule(int(param.get("step", 1)), episodes, full_episodes)
    high = kept_schedule(int(param["high"]), episodes, full_episodes)
    return {**param, "low": low, "high": low + step * max(0, (high - low) // step), "step": step}


def _best_params(spec: Any, storage: str) -> tuple[dict[str, Any], float, int]:
    """The chosen trial's parameters, loss and number (the lowest study loss)."""
    import optuna

    study = optuna.load_study(study_name=spec.name, storage=storage)
    best = study.best_trial
    assert best.value is not None
    return dict(best.params), float(best.value), best.number


def hyperparameter_markdown(
    table: HyperparameterTable,
    chosen: dict[str, dict[str, Any]],
    losses: dict[str, tuple[int, float]],
) -> str:
    """The chosen values beside the thesis's, one row per hyperparameter.

    Args:
        table: the thesis's hyperparameter table.
        chosen: set key -> our chosen configuration (DQNConfig fields, ``tmax_xy_n``).
        losses: set key -> (the chosen trial's number, its study loss).
    """
    head = ["hyperparameter"]
    for hp in table.sets.values():
        head += [f"{hp.label}: thesis", f"{hp.label}: ours"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]

    def cell(value: Any, ours: bool) -> str:
        if isinstance(value, tuple | list):
            return "-".join(str(int(v)) for v in value)
        fmt = format_value if ours else format_thesis
        return fmt(float(value))

    for name in FIELDS:
        row = [name]
        for key, hp in table.sets.items():
            row += [cell(getattr(hp, name), False), cell(chosen[key][name], True)]
        lines.append("| " + " | ".join(row) + " |")
    trial = ["chosen trial (study loss)"]
    for key in table.sets:
        number, loss = losses[key]
        trial += ["-", f"{number} ({format_value(loss)})"]
    lines.append("| " + " | ".join(trial) + " |")
    return "\n".join(lines)


def search_runner(result_id: str) -> Runner:
    """The runner of hyperparameter table ``result_id`` (4.3 or 4.6)."""

    def run(context: RunContext) -> Reproduction:
        tested_as, searches = SEARCHES[result_id]
        table = thesis_data().hyperparameter_table(result_id)
        options = _options(context)
        work = CATALOGUE[result_id].work[context.scale][0]  # type: ignore[index]
        chosen: dict[str, dict[str, Any]] = {}
        losses: dict[str, tuple[int, float]] = {}
        measured: list[Measured] = []
        notes = []
        full = CATALOGUE[result_id].work["full"][0].count("episodes")
        cut = min(1.0, work.count("episodes") / full)
        if cut < 1.0:
            notes.append(
                f"Epsilon's schedule keeps its shape at this scale: N_eps was searched over "
                f"the specs' range cut as the episodes ({work.count('episodes')} of {full}), "
                f"and the table shows the chosen N_eps at the thesis's budget (x {1 / cut:g})."
            )
        for search in searches:
            searched = search_spec(result_id, search, context.scale)
            name = Path(search.spec).stem
            spec = _run(context, searched, search.spec, f"{name} search")
            params, loss, number = _best_params(spec, options.storage)
            agent, env = spec.configs(params)
            chosen[search.key] = {**agent.to_dict(), "tmax_xy_n": env.tmax_xy_n}
            if cut < 1.0:  # the thesis's row is at its budget: compare like with like
                chosen[search.key]["eps_decay_episodes"] = round(agent.eps_decay_episodes / cut)
            losses[search.key] = (number, loss)
            retrain = {
                **searched,
                "name": study_name(result_id, search.key, context.scale, "chosen"),
                "kind": "grid",
                "test_episodes": work.count("test episodes"),
                "grid": {k: [v] for k, v in params.items()},
            }
            retrain.pop("search_space", None)
            retrain.pop("n_trials", None)
            retrain.pop("sampler", None)
            tested = _run(context, retrain, f"{search.spec} (chosen trial)", f"{name} chosen trial")
            (trained,) = read_trials(options.tracking_uri, tested.name).values()
            rule = RULES[search.loss]
            best, rows = column_rows(search.column, rule, trained)
            measured += rows
            notes.append(
                f"{search.column}: trial {number} has the lowest study loss ({loss:.4g}) of "
                f"the search's {work.count('trials')} complete trials (numbered as Optuna "
                f"numbers them, interrupted ones too); seed {best} of its retrained seeds is "
                f"{rule.text}."
            )
        preamble = f"{table.caption}.\n\n" + hyperparameter_markdown(table, chosen, losses)
        budget = (
            f"{work.count('trials')} trials x {work.count('seeds')} seeds x "
            f"{work.count('episodes')} episodes per search; the chosen trial's seeds tested on "
            f"{work.count('test episodes')} episodes each"
        )
        return Reproduction(
            tested_as,
            tuple(measured),
            seeds_text(range(work.count("seeds"))),
            budget,
            tuple(notes),
            preamble=preamble,
            heading=f"Table {result_id} (thesis §{table.section})",
        )

    return run


RUNNERS: dict[str, Runner] = {key: search_runner(key) for key in SEARCHES}
"""The IDs this module runs."""


__all__ = [
    "FIELDS",
    "RUNNERS",
    "SEARCHES",
    "Search",
    "hyperparameter_markdown",
    "kept_range",
    "search_spec",
]
