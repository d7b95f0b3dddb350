"""Table 5.2 regenerated: the 33 demonstrations of §5.4.1-5.4.2, with today's defaults.

Each initial condition is solved by the optimiser, discretised by the heuristic of Eq.
5.6-5.7 flown for round(t_f / dt) steps, shifted in hindsight (Eq. 5.8-5.9) and rolled out
in the environment (:func:`lander.guidance.demos.make_demonstration`). Everything is
deterministic, so the scale only chooses how many initial conditions run.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from lander.reward import glideslope_deg
from lander.vocabulary import XY_POSITION
from studies.reproduce.result import Reproduction
from studies.reproduce.table import Measured

SMOKE_INITIAL_CONDITIONS = (0, 16, 32)
"""Two corners of the box and its centre (32): seconds instead of half a minute."""
NEAR_LIMIT_DEG = 2.0
"""§5.4.1 counts the optimal trajectories that come within 2 deg of the glideslope limit."""


def _stats(values: list[float]) -> dict[str, float]:
    x = np.asarray(values, dtype=np.float64)
    # population std (ddof = 0), as lander.stats' terminal tables use
    return {
        "mean": float(x.mean()),
        "min": float(x.min()),
        "max": float(x.max()),
        "std": float(x.std()),
    }


def run_table_5_2(scale: str, progress: Callable[[int, int], None] | None = None) -> Reproduction:
    """Our numbers for Table 5.2 and the values its text states.

    Args:
        scale: ``full`` or ``reduced`` (all 33 initial conditions) or ``smoke``
            (:data:`SMOKE_INITIAL_CONDITIONS`).
        progress: called with (done, total) after each initial condition.
    """
    # The optimiser (cvxpy) loads only when a table is made, not when the IDs are listed.
    from lander.config import make_config
    from lander.guidance import GuidanceConfig
    from lander.guidance.demos import DemoRecord, demo_initial_conditions, make_demonstration

    env = make_config("demonstrations", observation="raw")
    guidance = GuidanceConfig(gs_lim_deg=env.gs_lim_deg, tz_max_n=env.tz_max_n)
    ics = demo_initial_conditions()
    chosen = list(SMOKE_INITIAL_CONDITIONS) if scale == "smoke" else list(range(len(ics)))
    records: list[Any] = []
    for done, i in enumerate(chosen, 1):
        records.append(make_demonstration(*ics[i], env, guidance))
        if progress is not None:
            progress(done, len(chosen))
    ok = [r for r in records if isinstance(r, DemoRecord)]
    if not ok:
        raise RuntimeError("no demonstration could be computed: every optimisation failed")
    gs = env.gs_lim_deg
    speeds = [math.hypot(r.terminal["xy_velocity_mps"], r.terminal["z_velocity_mps"]) for r in ok]
    pinpoint = [
        r.terminal[XY_POSITION] < env.r_lim_m and v < env.v_lim_mps
        for r, v in zip(ok, speeds, strict=True)
    ]
    opt_glideslope = [float(glideslope_deg(r.trajectory.position[:-1]).min()) for r in ok]
    measured = [
        Measured(
            "position_error_m",
            _stats([r.heuristic_position_error_m for r in ok]),
            "ours: heuristic flight's end (Eq. 5.9 as written)",
        ),
        Measured(
            "position_error_m",
            _stats([r.position_error_m for r in ok]),
            "ours: initial-position shift applied",
        ),
        Measured("velocity_error_mps", _stats([r.velocity_error_mps for r in ok])),
        Measured("fuel_kg", _stats([r.terminal["fuel_kg"] for r in ok])),
        Measured("trajectories", {"count": len(ok)}, f"ours (of {len(chosen)})"),
        Measured("optimiser_fuel_kg", {"mean": float(np.mean([r.trajectory.fuel_kg for r in ok]))}),
        Measured(
            "near_glideslope_limit", {"count": sum(g < gs + NEAR_LIMIT_DEG for g in opt_glideslope)}
        ),
        Measured("pinpoint_soft_landings", {"count": sum(pinpoint)}),
        Measured(
            "below_glideslope_limit",
            {"count": sum(r.terminal["min_glideslope_deg"] < gs for r in ok)},
            "ours: every state",
        ),
        Measured(
            "below_glideslope_limit",
            {"count": sum(r.min_glideslope_before_last_deg < gs for r in ok)},
            "ours: without the last state before touchdown",
        ),
    ]
    notes = (
        f"Optimiser: thesis Tz form, {guidance.n_nodes} nodes, the lowest-fuel t_f "
        f"(slack {guidance.t_f_slack_s:g} s); heuristic flown for {guidance.hindsight_horizon} "
        "(round(t_f / dt) steps), then the hindsight shift of Eq. 5.8-5.9.",
        "Position error: the thesis's Eq. 5.9 takes it at the end of the heuristic's flight "
        "from the optimal initial state; the shift actually applied is taken after the "
        "velocity shift of Eq. 5.8 (both shown).",
        "std is the population std over the trajectories; the last state before touchdown "
        "sits a few cm up, its glideslope set by the last action alone.",
    )
    budget = f"{len(chosen)} of the {len(ics)} initial conditions of §5.4.1"
    seeds = "none (the optimiser and the heuristic are deterministic)"
    return Reproduction("5.2", tuple(measured), seeds, budget, notes)


__all__ = ["NEAR_LIMIT_DEG", "SMOKE_INITIAL_CONDITIONS", "run_table_5_2"]
