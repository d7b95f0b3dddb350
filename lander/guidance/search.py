"""Time-of-flight search: a coarse sweep of t_f, golden-section refinement, optional slack."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from lander.guidance.problem import DescentProblem, GuidanceConfig, Trajectory

_PROBLEMS: dict[GuidanceConfig, DescentProblem] = {}
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


#: Settings of the t_f search and of the demonstrations, which leave the compiled problem as
#: it is (reset to their defaults in the cache key).
SEARCH_FIELDS = (
    "t_min_s",
    "t_max_s",
    "coarse_points",
    "golden_tol_s",
    "t_f_slack_s",
    "hindsight_horizon",
)
GUIDANCE_DEFAULTS = GuidanceConfig().to_dict()


def problem_for(config: GuidanceConfig) -> DescentProblem:
    """The compiled DPP problem for a config (one per node count and constraint set; the
    search and demonstration settings do not change the problem)."""
    key = config.replace(**{name: GUIDANCE_DEFAULTS[name] for name in SEARCH_FIELDS})
    if key not in _PROBLEMS:
        _PROBLEMS[key] = DescentProblem(key)
    return _PROBLEMS[key]


def t_max_for(mass: float, config: GuidanceConfig) -> float:
    """Upper end of the t_f search: below m0 / (alpha_T rho2), where z0(t) is undefined."""
    limit = 0.98 * mass / (config.alpha_t * config.rho2_n)
    return min(limit, config.t_max_s if config.t_max_s is not None else 100.0)


def solve_min_fuel(
    position: ArrayLike,
    velocity: ArrayLike,
    mass: float,
    config: GuidanceConfig | None = None,
    t_min_s: float | None = None,
    t_max_s: float | None = None,
) -> Trajectory:
    """Lowest-fuel feasible trajectory to r = v = 0 over t_f in [t_min, t_max].

    With ``config.t_f_slack_s`` > 0 the problem is solved once more at the chosen t_f plus
    the slack, and that solve is the result (the slack may take t_f beyond t_max, never
    beyond the burn-out time). Infeasible or inaccurate solves never raise: the result's
    ``status`` and ``message`` say what happened (``infeasible`` if no t_f of the sweep
    was feasible).
    """
    c = config or GuidanceConfig()
    r0 = np.asarray(position, dtype=np.float64)
    v0 = np.asarray(velocity, dtype=np.float64)
    if (
        r0.shape != (3,)
        or v0.shape != (3,)
        or not (np.isfinite(r0).all() and np.isfinite(v0).all())
    ):
        return Trajectory(
            "invalid", math.nan, message="position and velocity need 3 finite numbers"
        )
    problem = problem_for(c)
    lo = c.t_min_s if t_min_s is None else t_min_s
    hi = t_max_for(mass, c) if t_max_s is None else t_max_s
    if not lo < hi:
        return Trajectory("invalid", math.nan, message=f"empty t_f range [{lo:.1f}, {hi:.1f}] s")
    solves: list[Trajectory] = []

    def fuel(t_f: float) -> float:
        traj = problem.solve(r0, v0, mass, t_f)
        solves.append(traj)
        return traj.fuel_kg if traj.ok else math.inf

    grid = np.linspace(lo, hi, c.coarse_points)
    costs = [fuel(float(t)) for t in grid]
    best = int(np.argmin(costs))
    if not math.isfinite(costs[best]):
        statuses = sorted({s.status for s in solves})
        return Trajectory(
            "infeasible",
            math.nan,
            n_solves=len(solves),
            solve_time_s=sum(s.solve_time_s for s in solves),
            message=f"no feasible t_f in [{lo:.1f}, {hi:.1f}] s (solver said {statuses}): the "
            "state may be outside the glideslope cone or too fast to stop",
        )
    a = float(grid[max(best - 1, 0)])
    b = float(grid[min(best + 1, len(grid) - 1)])
    # Golden-section search on the bracket around the best coarse point.
    x1, x2 = b - _GOLDEN * (b - a), a + _GOLDEN * (b - a)
    f1, f2 = fuel(x1), fuel(x2)
    while b - a > c.golden_tol_s:
        if f1 <= f2:
            b, x2, f2 = x2, x1, f1
            x1 = b - _GOLDEN * (b - a)
            f1 = fuel(x1)
        else:
            a, x1, f1 = x1, x2, f2
            x2 = a + _GOLDEN * (b - a)
            f2 = fuel(x2)
    feasible = [s for s in solves if s.ok]
    result = min(feasible, key=lambda s: s.fuel_kg)
    if c.t_f_slack_s > 0:
        t_f = result.t_f + c.t_f_slack_s
        result = problem.solve(r0, v0, mass, t_f)
        solves.append(result)
        if not result.ok:
            result.message = (
                f"no solution at the chosen t_f plus t_f_slack_s = {c.t_f_slack_s} s "
                f"({t_f:.2f} s): {result.message}"
            )
    result.n_solves = len(solves)
    result.solve_time_s = sum(s.solve_time_s for s in solves)
    return result


__all__ = ["problem_for", "solve_min_fuel", "t_max_for"]
