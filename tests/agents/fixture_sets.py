"""Fixtures that hold one set of the old code's numbers per CPU it ran on: a run must match
one set bit for bit (rounding differs between CPUs, and training soon turns that into other
actions)."""

from __future__ import annotations

from typing import Any

import pandas as pd

from agents.dqn import DQNTrainer, curve_frame
from lander.vocabulary import Z_POSITION

RECORDED_SINCE = (Z_POSITION,)
"""Episode columns that the fixtures' old code did not record yet."""


def rows_mismatch(trainer: DQNTrainer, rows: list[Any]) -> str | None:
    """How the trainer's episode rows differ from ``rows``, or None when they are equal
    (in the columns the old code recorded; the trainer's frame may add RECORDED_SINCE)."""
    ours, old = curve_frame(trainer.rows), curve_frame(rows)
    added = [c for c in ours.columns if c not in old.columns and c in RECORDED_SINCE]
    try:
        pd.testing.assert_frame_equal(ours.drop(columns=added), old, check_exact=True)
    except AssertionError as exc:
        return f"episode rows: {exc}"
    return None


def assert_one_matches(tried: dict[str, str | None], at_least: int = 1) -> None:
    """At least ``at_least`` sets were tried (set -> why it does not match, None: it does)
    and one of them matches."""
    assert len(tried) >= at_least, f"{len(tried)} sets tried, fewer than {at_least}"
    assert None in tried.values(), "\n".join(f"{k}: {v}" for k, v in tried.items())
