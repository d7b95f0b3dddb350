"""Terminal-state tables in the format of thesis Table 4.4."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import pandas as pd

from lander.vocabulary import (
    EPISODE_COUNT,
    GLIDESLOPE_OK,
    GLIDESLOPE_RATE,
    SUCCESS,
    SUCCESS_RATE,
    TERMINAL_LABELS,
    TERMINAL_METRICS,
)


def terminal_frame(episodes: Iterable[Mapping[str, Any]] | pd.DataFrame) -> pd.DataFrame:
    """Per-episode terminal statistics (``info["terminal"]`` dicts) as a DataFrame."""
    frame = episodes.copy() if isinstance(episodes, pd.DataFrame) else pd.DataFrame(list(episodes))
    missing = [c for c in TERMINAL_METRICS if c not in frame.columns]
    missing += [c for c in (SUCCESS, GLIDESLOPE_OK) if c not in frame.columns]
    if missing:
        raise ValueError(f"terminal statistics are missing columns {missing}")
    return frame


def reward_hacking(frame: pd.DataFrame, v_lim_mps: float = 2.0) -> dict[str, int]:
    """Counts that expose reward hacking (Appendix A, chapter 4): episodes that reached
    r_z <= 0, that ended by truncation (hovering), and that landed faster than v_lim."""
    landed = frame["landed"].astype(bool) if "landed" in frame else pd.Series(False, frame.index)
    truncated = (
        frame["truncated"].astype(bool) if "truncated" in frame else pd.Series(False, frame.index)
    )
    speed = (
        frame["xy_velocity_mps"].astype(float) ** 2 + frame["z_velocity_mps"].astype(float) ** 2
    ) ** 0.5
    return {
        "landed": int(landed.sum()),
        "truncated": int(truncated.sum()),
        "hard_landings": int((landed & (speed >= v_lim_mps)).sum()),
    }


def terminal_table(
    episodes: Iterable[Mapping[str, Any]] | pd.DataFrame, v_lim_mps: float = 2.0
) -> pd.DataFrame:
    """Mean, min, max and std of the terminal state over finished episodes (Table 4.4).

    Args:
        episodes: terminal-statistics dicts (``info["terminal"]``) or a DataFrame of them.
        v_lim_mps: the landing-speed limit of the hard-landing count.

    Returns:
        A DataFrame indexed by metric (with units) with columns mean, min, max, std, and
        ``attrs`` holding ``episodes``, ``success_rate``, ``glideslope_rate`` and the
        reward-hacking counts of :func:`reward_hacking` (``landed``, ``truncated``,
        ``hard_landings``).
    """
    frame = terminal_frame(episodes)
    if frame.empty:
        raise ValueError("terminal_table needs at least one finished episode")
    rows = {}
    for column in TERMINAL_METRICS:
        label, unit = TERMINAL_LABELS[column]
        values = frame[column].astype(float)
        rows[f"{label} ({unit})"] = {
            "mean": values.mean(),
            "min": values.min(),
            "max": values.max(),
            "std": values.std(ddof=0),
        }
    table = pd.DataFrame.from_dict(rows, orient="index")
    table.index.name = "terminal state"
    table.attrs[EPISODE_COUNT] = len(frame)
    table.attrs[SUCCESS_RATE] = float(frame[SUCCESS].astype(float).mean())
    table.attrs[GLIDESLOPE_RATE] = float(frame[GLIDESLOPE_OK].astype(float).mean())
    if "landed" in frame.columns:
        table.attrs["landed_rate"] = float(frame["landed"].astype(float).mean())
    table.attrs.update(reward_hacking(frame, v_lim_mps))
    table.attrs["v_lim_mps"] = v_lim_mps
    return table


def terminal_table_markdown(
    episodes: Iterable[Mapping[str, Any]] | pd.DataFrame,
    floatfmt: str = ".3f",
    v_lim_mps: float = 2.0,
) -> str:
    """The terminal table as Markdown, with the rates and reward-hacking counts below it."""
    table = terminal_table(episodes, v_lim_mps)
    text = table.to_markdown(floatfmt=floatfmt)
    a = table.attrs
    lines = [
        text,
        "",
        f"episodes: {a['episodes']}, success rate: {a['success_rate']:.1%}, "
        f"glideslope satisfied: {a['glideslope_rate']:.1%}"
        + (f", landed: {a['landed_rate']:.1%}" if "landed_rate" in a else ""),
        f"reward hacking: {a['landed']} of {a['episodes']} reached r_z <= 0, "
        f"{a['truncated']} truncated (hovering), {a['hard_landings']} landed at >= "
        f"{a['v_lim_mps']:g} m/s",
    ]
    return "\n".join(lines)


__all__ = [
    "reward_hacking",
    "terminal_frame",
    "terminal_table",
    "terminal_table_markdown",
]
