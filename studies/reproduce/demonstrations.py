"""Table 5.2 regenerated: the 33 demonstrations of §5.4.1-5.4.2, with today's defaults.

Each initial condition is solved by the optimiser, discretised by the heuristic of Eq.
5.6-5.7 flown for round(t_f / dt) steps, shifted in hindsight (Eq. 5.8-5.9) and rolled out
in the environment (:func:`lander.guidance.demos.make_demonstration`). Everything is
deterministic, so the scale only chooses how many initial conditions run.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from lander.reward import glideslope_deg
from lander.vocabulary import XY_POSITION
from studies.reproduce.result import Reproduction, RunContext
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


def run_table_5_2(context: RunContext) -> Reproduction:
    """Our numbers for Table 5.2 and the values its text states.

    ``context.scale``: ``full`` or ``reduced`` (all 33 initial conditions) or ``smoke``
    (:data:`SMOKE_INITIAL_CONDITIONS`). Nothing is stored: it takes under a minute.
    """
    # The optimiser (cvxpy) loads only when a table is made, not when the IDs are listed.
    from lander.config import make_config
    from lander.guidance import GuidanceConfig
    from lander.guidance.demos import DemoRecord, demo_initial_conditions, make_demonstration

    env = make_config("demonstrations", observation="raw")
    guidance = GuidanceConfig(gs_lim_deg=env.gs_lim_deg, tz_max_n=env.tz_max_n)
    ics = demo_initial_conditions()
    chosen = list(SMOKE_INITIAL_CONDITIONS) if context.scale == "smoke" else list(range(len(ics)))
    records: list[Any] = []
    for done, i in enumerate(chosen, 1):
        records.append(make_demonstration(*ics[i], env, guidance))
        context.report("demonstrations", done, len(chosen), "trajectory")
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
            f"ours: states above {env.gs_floor_m:g} m (the success test's)",
        ),
        Measured(
            "below_glideslope_limit",
            {"count": sum(r.terminal["min_glideslope_all_deg"] < gs for r in ok)},
            "ours: every state (Eq. 4.5 as written)",
        ),
        Measured(
            "below_glideslope_limit",
            {"count": sum(r.min_glideslope_before_last_deg < gs for r in ok)},
            "ours: every state but the last before touchdown",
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


DEMO_FILE = "demos-raw.npz"
"""The raw-state demonstration file a scale's stores hold (Tables 5.4, 6.x)."""


def demo_file(context: RunContext) -> Path:
    """The raw-state demonstration file of ``context``'s stores, made on first use.

    The 33 demonstrations of §5.4.1 with today's defaults (those of ``lander demos
    --state raw``); at smoke scale, those of :data:`SMOKE_INITIAL_CONDITIONS`. It is written
    whole or not at all (a temporary file renamed), so an interrupt leaves no broken file.
    """
    from lander.config import make_config
    from lander.demo_file import save_demonstrations
    from lander.guidance import GuidanceConfig
    from lander.guidance.demos import make_demonstrations

    path = context.stores / DEMO_FILE
    if path.is_file():
        return path
    env = make_config("demonstrations", observation="raw")
    guidance = GuidanceConfig(gs_lim_deg=env.gs_lim_deg, tz_max_n=env.tz_max_n)
    chosen = SMOKE_INITIAL_CONDITIONS if context.scale == "smoke" else None

    def progress(done: int, total: int) -> None:
        context.report("demonstrations", done, total, "trajectory")

    demos, _, _ = make_demonstrations("raw", guidance, env, progress, chosen)
    partial = path.with_suffix(".partial.npz")
    save_demonstrations(partial, demos, env, extra={"guidance": guidance.to_dict()})
    partial.replace(path)
    return path


__all__ = ["DEMO_FILE", "NEAR_LIMIT_DEG", "SMOKE_INITIAL_CONDITIONS", "demo_file", "run_table_5_2"]
