"""Terminal-state tables in the format of thesis Table 4.4."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import pandas as pd

#: (column of the per-episode frame, row label of the table, unit).
TABLE_METRICS = (
    ("xy_position_m", "xy-position", "m"),
    ("xy_velocity_mps", "xy-velocity", "m/s"),
    ("z_velocity_mps", "z-velocity", "m/s"),
    ("fuel_kg", "fuel", "kg"),
)


def episodes_frame(episodes: Iterable[Mapping[str, Any]] | pd.DataFrame) -> pd.DataFrame:
    """Per-episode terminal statistics (``info["terminal"]`` dicts) as a DataFrame."""
    frame = episodes.copy() if isinstance(episodes, pd.DataFrame) else pd.DataFrame(list(episodes))
    missing = [c for c, _, _ in TABLE_METRICS if c not in frame.columns]
    missing += [c for c in ("success", "glideslope_ok") if c not in frame.columns]
    if missing:
        raise ValueError(f"terminal statistics are missing columns {missing}")
    return frame


def terminal_table(episodes: Iterable[Mapping[str, Any]] | pd.DataFrame) -> pd.DataFrame:
    """Mean, min, max and std of the terminal state over finished episodes (Table 4.4).

    Args:
        episodes: terminal-statistics dicts (``info["terminal"]``) or a DataFrame of them.

    Returns:
        A DataFrame indexed by metric (with units) with columns mean, min, max, std, and
        ``attrs`` holding ``episodes``, ``success_rate`` and ``glideslope_rate``.
    """
    frame = episodes_frame(episodes)
    if frame.empty:
        raise ValueError("terminal_table needs at least one finished episode")
    rows = {}
    for column, label, unit in TABLE_METRICS:
        values = frame[column].astype(float)
        rows[f"{label} ({unit})"] = {
            "mean": values.mean(),
            "min": values.min(),
            "max": values.max(),
            "std": values.std(ddof=0),
        }
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index.name = "terminal state"
    table.attrs["episodes"] = len(frame)
    table.attrs["success_rate"] = float(frame["success"].astype(float).mean())
    table.attrs["glideslope_rate"] = float(frame["glideslope_ok"].astype(float).mean())
    if "landed" in frame.columns:
        table.attrs["landed_rate"] = float(frame["landed"].astype(float).mean())
    return table


def terminal_table_markdown(
    episodes: Iterable[Mapping[str, Any]] | pd.DataFrame, floatfmt: str = ".3f"
) -> str:
    """The terminal table as Markdown, with the success and glideslope rates below it."""
    table = terminal_table(episodes)
    text = table.to_markdown(floatfmt=floatfmt)
    a = table.attrs
    lines = [
        text,
        "",
        f"episodes: {a['episodes']}, success rate: {a['success_rate']:.1%}, "
        f"glideslope satisfied: {a['glideslope_rate']:.1%}"
        + (f", landed: {a['landed_rate']:.1%}" if "landed_rate" in a else ""),
    ]
    return "\n".join(lines)


__all__ = ["TABLE_METRICS", "episodes_frame", "terminal_table", "terminal_table_markdown"]
