"""The regression fixtures' one set of numbers, made at the portable arithmetic level
(lander.numerics), which every x86-64 CPU with AVX2 computes alike: a run must match it bit
for bit."""

from __future__ import annotations

from typing import Any

import pandas as pd

from agents.dqn import DQNTrainer, curve_frame
from lander.vocabulary import Z_POSITION

RECORDED_SINCE = (Z_POSITION, "min_glideslope_all_deg", "glideslope_ok_all")
"""Episode columns that the fixtures' old code did not record yet (its glideslope columns
took every state, as today's ``*_all`` ones do)."""


def rows_mismatch(trainer: DQNTrainer, rows: list[Any]) -> str | None:
    """How the trainer's episode rows differ from ``rows``, or None when they are equal
    (in the columns the old code recorded; the trainer's frame may add RECORDED_SINCE)."""
    ours, old = curve_frame(trainer.rows), curve_frame(rows)
    if "min_glideslope_all_deg" not in old.columns and "min_glideslope_all_deg" in ours:
        # The old code's glideslope took every state: today's "every state" columns (rows
        # a resumed old checkpoint brought with it have only the old ones).
        ours = ours.assign(
            min_glideslope_deg=ours["min_glideslope_all_deg"].fillna(ours["min_glideslope_deg"]),
            glideslope_ok=ours["glideslope_ok_all"].fillna(ours["glideslope_ok"]).astype(bool),
        )
    added = [c for c in ours.columns if c not in old.columns and c in RECORDED_SINCE]
    try:
        pd.testing.assert_frame_equal(ours.drop(columns=added), old, check_exact=True)
    except AssertionError as exc:
        return f"episode rows: {exc}"
    return None
