"""Test episodes flown again from stored networks, for a metric a stored test lacks.

A store recorded before a terminal metric was kept (the altitude at the end,
``z_position_m``, came later than Table A.3's first run) holds every seed's network and
test episodes without that column. Its table flies each such seed's test again from the
stored network, with the study's own test protocol (the same environment, episode count
and episode seeds), and checks that every column the stored test has comes out the same:
the new test is then the stored one with the missing column added. Nothing is written
back to the store.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from studies.errors import StudyError

if TYPE_CHECKING:
    from studies.reproduce.training import Trained
    from studies.spec import StudySpec


ANEW = "train it anew: the same command with a new --out folder"
"""What a refusal tells the user to do: the stored tests cannot be completed."""


def lacking(trained: Trained, metrics: Sequence[str]) -> list[int]:
    """The seeds whose stored test episodes lack one of ``metrics``."""
    return [s for s, t in trained.tests.items() if any(m not in t.columns for m in metrics)]


def retest(
    tracking_uri: str,
    spec: StudySpec,
    params: dict[str, Any],
    trained: Trained,
    metrics: Sequence[str],
    report: Callable[[int, int], None] | None = None,
) -> Trained:
    """``trained`` with the test of every seed that lacks one of ``metrics`` flown again,
    and a note for the table saying so in its ``retested``.

    Args:
        tracking_uri: the store of the seeds' runs.
        spec: the study that trained them; ``params`` its trial's parameters.
        trained: the trial's seeds as read back (their run ids among them).
        metrics: the columns the table needs.
        report: called with (seeds done, seeds to do) as the tests fly.

    Returns:
        the seeds with complete tests (``trained`` itself when none lacked a metric).

    Raises:
        StudyError: the agent kind cannot fly a stored network, a network is missing, or
            a new test is not the stored one (its episode count, a column it does not
            record, a value of a column both have).
    """
    seeds = lacking(trained, metrics)
    if not seeds:
        return trained
    from mlflow.tracking import MlflowClient

    from agents.registry import kind_of
    from studies.spec import PRESET_PARAM

    kind = kind_of(str(params.get(PRESET_PARAM, spec.agent.preset)))
    missing = ", ".join(_missing(trained, seeds, metrics))
    if kind.policy_of is None:
        raise StudyError(
            f"study {spec.name!r}: its tests lack {missing} and the {kind.name} agent's "
            f"stored networks cannot be flown again; {ANEW}"
        )
    _, env = spec.configs(params)
    test_env = env.replace(**spec.test_env) if spec.test_env else env
    client = MlflowClient(tracking_uri)
    tests = dict(trained.tests)
    with tempfile.TemporaryDirectory() as tmp:
        for done, seed in enumerate(seeds):
            if report is not None:
                report(done, len(seeds))
            folder = Path(tmp) / str(seed)
            folder.mkdir()
            run_id = trained.runs[seed]
            for artifact in client.list_artifacts(run_id):
                if artifact.path.endswith(".pt"):
                    client.download_artifacts(run_id, artifact.path, str(folder))
            try:
                weights = kind.load_weights(folder, seed)
            except FileNotFoundError as exc:
                raise StudyError(f"study {spec.name!r}, seed run {run_id}: {exc}") from None
            _, frame = kind.evaluate(kind.policy_of(weights), spec.test_episodes, test_env, seed)
            _check_same(trained.tests[seed], frame, f"study {spec.name!r}, seed {seed}")
            tests[seed] = frame
    if report is not None:
        report(len(seeds), len(seeds))
    note = (
        f"The stored test episodes lacked {missing}: "
        f"{len(seeds)} seeds were tested again from their stored networks, with the same "
        "environment and episode seeds, and every stored column came out the same."
    )
    return replace(trained, tests=tests, retested=note)


def _missing(trained: Trained, seeds: Sequence[int], metrics: Sequence[str]) -> list[str]:
    return [m for m in metrics if any(m not in trained.tests[s].columns for s in seeds)]


def _check_same(stored: pd.DataFrame, flown: pd.DataFrame, where: str) -> None:
    """Refuse a new test that is not the stored one in every column the stored one has."""
    if len(stored) != len(flown):
        raise StudyError(f"{where}: {len(flown)} test episodes flown, {len(stored)} stored; {ANEW}")
    unknown = [c for c in stored.columns if c not in flown.columns]
    if unknown:
        raise StudyError(
            f"{where}: the stored test has columns that no test records ({unknown}); {ANEW}"
        )
    old = stored.sort_values("episode", ignore_index=True)
    new = flown.sort_values("episode", ignore_index=True)
    differ = [c for c in old.columns if not _same(old[c], new[c])]
    if differ:
        raise StudyError(
            f"{where}: flown again from its stored network, its test differs from the stored "
            f"one in {differ} (another machine, or another version of the code?); {ANEW}"
        )


def _same(old: pd.Series, new: pd.Series) -> bool:
    nan_equal = old.dtype.kind == "f" and new.dtype.kind == "f"
    return bool(np.array_equal(old.to_numpy(), new.to_numpy(), equal_nan=nan_equal))


__all__ = ["ANEW", "lacking", "retest"]
