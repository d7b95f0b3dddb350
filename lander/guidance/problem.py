"""Minimum-fuel powered descent as a convex program (docs/guidance.md, thesis Eq. 5.21-5.40).

The lossless convexification of Acikmese & Ploen: controls u = F_T / m and sigma = Gamma / m,
log-mass z = ln m, N Euler steps of dt = t_f / N with zero-order hold. One cvxpy problem is
built per node count, in DPP form, and re-solved by changing its Parameters (initial
state, dt and the t_f-dependent mass bounds), in scaled units (km, 10 s) because SI units
gave inaccurate solves.
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Annotated, ClassVar, Literal

import cvxpy as cp
import numpy as np
from numpy.typing import NDArray
from pydantic import BeforeValidator, Field, model_validator

from lander.config import RHO_2_N
from lander.configmodel import (
    Allowed,
    ConfigModel,
    NonNegative,
    Positive,
    as_float_tuple,
    require,
)

Array = NDArray[np.float64]
TzConstraint = Literal["thesis", "lossless", "off"]
HindsightHorizon = Literal["t_f", "touchdown"]

LENGTH_M = 1000.0  # scaled length unit
TIME_S = 10.0  # scaled time unit
ACCEL = LENGTH_M / TIME_S**2  # scaled acceleration unit, m/s^2
SPEED = LENGTH_M / TIME_S  # scaled speed unit, m/s


class GuidanceConfig(ConfigModel):
    """Constraints and solver settings of the optimal-control problem (Table 5.1 text)."""

    config_label: ClassVar[str] = "guidance"

    rho1_n: NonNegative = 0.0
    """Minimum thrust magnitude."""
    rho2_n: Positive = RHO_2_N
    """Maximum thrust magnitude."""
    tz_max_n: Positive = 12_000.0
    """Maximum vertical thrust."""
    tz_constraint: TzConstraint = "thesis"
    """``thesis``: u_z <= sigma Tz_max / rho2 (Eq. 5.26, lossy; reproduces 340 kg);
    ``lossless``: u_z <= Tz_max e^-z0 (1 - (z - z0)); ``off``: no vertical limit."""
    gs_lim_deg: Annotated[
        float, Field(ge=0, lt=90, allow_inf_nan=False), Allowed("a number in [0, 90)")
    ] = 30.0
    """Glideslope cone half-angle above the horizontal (Eq. 5.10)."""
    pointing_deg: Positive = 90.0
    """Maximum angle between thrust and +z (Eq. 5.27)."""
    dry_mass_kg: Positive | None = None
    """Optional final-mass floor (off: the thesis gives no dry mass)."""
    isp_s: Positive = 210.0
    g_ref_mps2: Positive = 9.81
    gravity_mps2: Annotated[
        tuple[float, float, float],
        BeforeValidator(as_float_tuple),
        Allowed("three numbers (m/s^2)"),
    ] = (0.0, 0.0, -3.7114)
    n_nodes: Annotated[int, Field(ge=5), Allowed("an integer >= 5")] = 100
    """Time steps of the discretisation."""
    discretisation: Literal["euler", "exact"] = "euler"
    """``euler``: r_k+1 = r_k + dt v_k (Eq. 5.36, the thesis; the flown trajectory then
    misses by about dt/2 x the velocity change); ``exact``: adds dt^2/2 (g + u_k), exact
    for the zero-order-hold acceleration."""
    solver: str = "CLARABEL"
    t_min_s: Positive = 20.0
    t_max_s: Positive | None = None
    """None: 0.98 m0 / (alpha_T rho2), capped at the env horizon of 100 s."""
    coarse_points: Annotated[int, Field(ge=2), Allowed("an integer >= 2")] = 8
    """t_f values of the coarse sweep before golden-section refinement."""
    golden_tol_s: Positive = 0.25
    t_f_slack_s: Annotated[
        float, Field(ge=0, allow_inf_nan=False), Allowed("a finite number of seconds >= 0")
    ] = 0.0
    """Seconds added to the t_f the search chooses; the trajectory is re-solved there
    (0: the lowest-fuel t_f, which lies at the edge of feasibility)."""
    hindsight_horizon: HindsightHorizon = "t_f"
    """How long the discretised heuristic flies before the hindsight shifts of the
    demonstrations: ``t_f``: exactly round(t_f / dt) environment steps, the errors taken at
    t_f (Eq. 5.8-5.9); ``touchdown``: until the episode ends (touchdown or step limit)."""

    @model_validator(mode="after")
    def _consistent(self) -> GuidanceConfig:
        require(self.rho1_n < self.rho2_n, "rho1_n", self.rho1_n, f"< rho2_n = {self.rho2_n}")
        return self

    @property
    def alpha_t(self) -> float:
        return 1.0 / (self.isp_s * self.g_ref_mps2)


@dataclass
class Trajectory:
    """A solved (or failed) descent: nodes t (N+1), position/velocity (N+1, 3) in m, m/s,
    mass (N+1) kg, thrust (N, 3) N held over [t_k, t_k+1)."""

    status: str
    t_f: float
    t: Array = field(default_factory=lambda: np.zeros(0))
    position: Array = field(default_factory=lambda: np.zeros((0, 3)))
    velocity: Array = field(default_factory=lambda: np.zeros((0, 3)))
    mass: Array = field(default_factory=lambda: np.zeros(0))
    thrust: Array = field(default_factory=lambda: np.zeros((0, 3)))
    fuel_kg: float = math.nan
    acceleration: Array = field(default_factory=lambda: np.zeros((0, 3)))
    """u = F_T / m per node interval, m/s^2 (what the optimiser actually plans)."""
    solve_time_s: float = 0.0
    n_solves: int = 1
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "optimal"

    def thrust_at(self, t_s: Array) -> Array:
        """Zero-order-hold thrust at times ``t_s`` (zero after t_f)."""
        idx = np.floor(np.asarray(t_s) / (self.t_f / len(self.thrust))).astype(int)
        out = np.zeros((len(idx), 3))
        inside = (idx >= 0) & (idx < len(self.thrust))
        out[inside] = self.thrust[idx[inside]]
        return out

    def velocity_at(self, t_s: Array) -> Array:
        """Linearly interpolated velocity at ``t_s``; zero after t_f (Eq. 5.7's hold)."""
        t_s = np.asarray(t_s, dtype=np.float64)
        out = np.stack([np.interp(t_s, self.t, self.velocity[:, i]) for i in range(3)], axis=1)
        out[t_s >= self.t_f] = 0.0
        return out


class DescentProblem:
    """The DPP problem for one node count; :meth:`solve` sets Parameters and solves."""

    def __init__(self, config: GuidanceConfig) -> None:
        c = config
        n = c.n_nodes
        self.config = c
        self.r0 = cp.Parameter(3)
        self.v0 = cp.Parameter(3)
        self.zinit = cp.Parameter()
        self.dt = cp.Parameter(nonneg=True)
        self.half_dt2 = cp.Parameter(nonneg=True)
        self.z0 = cp.Parameter(n + 1)
        self.mu_max = cp.Parameter(n + 1, nonneg=True)  # rho2 e^-z0, scaled acceleration
        self.mu_min = cp.Parameter(n + 1, nonneg=True)  # rho1 e^-z0
        self.mu_tz = cp.Parameter(n + 1, nonneg=True)  # Tz_max e^-z0
        # mu (1 - (z - z0)) = mu (1 + z0) - mu z: the products of parameters are
        # precomputed so that the constraints stay DPP (parameter x variable only).
        self.mu_max_1z0 = cp.Parameter(n + 1)
        self.mu_tz_1z0 = cp.Parameter(n + 1)
        r, v = cp.Variable((n + 1, 3)), cp.Variable((n + 1, 3))
        z, u, s = cp.Variable(n + 1), cp.Variable((n, 3)), cp.Variable(n)
        self.r, self.v, self.z, self.u, self.sigma = r, v, z, u, s
        g = np.asarray(c.gravity_mps2) / ACCEL
        alpha = c.alpha_t * ACCEL * TIME_S  # dz per scaled time per unit scaled sigma
        dz = z[:n] - self.z0[:n]
        cons = [
            r[0] == self.r0,
            v[0] == self.v0,
            z[0] == self.zinit,
            r[n] == 0,
            v[n] == 0,
            r[1:]
            == r[:n]
            + self.dt * v[:n]
            + (  # Eq. 5.36-5.39, zero-order hold
                self.half_dt2 * (u + np.tile(g, (n, 1))) if c.discretisation == "exact" else 0
            ),
            v[1:] == v[:n] + self.dt * (u + np.tile(g, (n, 1))),
            z[1:] == z[:n] - alpha * self.dt * s,  # Eq. 5.40
            cp.norm(u, axis=1) <= s,  # Eq. 5.22
            s <= self.mu_max_1z0[:n] - cp.multiply(self.mu_max[:n], z[:n]),  # Eq. 5.23
        ]
        if c.rho1_n > 0:
            d = cp.Variable(n)
            cons += [d == dz, cp.multiply(self.mu_min[:n], 1 - d + cp.square(d) / 2) <= s]
        if c.tz_constraint == "thesis":
            cons.append(u[:, 2] <= s * (c.tz_max_n / c.rho2_n))  # Eq. 5.26
        elif c.tz_constraint == "lossless":
            cons.append(u[:, 2] <= self.mu_tz_1z0[:n] - cp.multiply(self.mu_tz[:n], z[:n]))
        cons.append(u[:, 2] >= s * math.cos(math.radians(c.pointing_deg)))  # Eq. 5.27
        if c.gs_lim_deg > 0:
            cot = 1.0 / math.tan(math.radians(c.gs_lim_deg))
            cons.append(cp.norm(r[:, 0:2], axis=1) <= r[:, 2] * cot)  # Eq. 5.10
        if c.dry_mass_kg is not None:
            cons.append(z[n] >= math.log(c.dry_mass_kg))
        self.problem = cp.Problem(cp.Minimize(self.dt * cp.sum(s)), cons)
        assert self.problem.is_dpp()

    def solve(self, position: Array, velocity: Array, mass: float, t_f: float) -> Trajectory:
        c, n = self.config, self.config.n_nodes
        rate = c.alpha_t * c.rho2_n
        t = np.linspace(0.0, t_f, n + 1)
        if mass - rate * t_f <= 0:
            return Trajectory("infeasible", t_f, message=f"t_f = {t_f:.1f} s burns all mass")
        z0 = np.log(mass - rate * t)  # Eq. 5.25: mass at full thrust, the reference
        self.r0.value = np.asarray(position, float) / LENGTH_M
        self.v0.value = np.asarray(velocity, float) / SPEED
        self.zinit.value = math.log(mass)
        self.dt.value = t_f / n / TIME_S
        self.half_dt2.value = 0.5 * self.dt.value**2
        self.z0.value = z0
        self.mu_max.value = c.rho2_n * np.exp(-z0) / ACCEL
        self.mu_min.value = c.rho1_n * np.exp(-z0) / ACCEL
        self.mu_tz.value = c.tz_max_n * np.exp(-z0) / ACCEL
        self.mu_max_1z0.value = self.mu_max.value * (1.0 + z0)
        self.mu_tz_1z0.value = self.mu_tz.value * (1.0 + z0)
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # an inaccurate solve is reported by status
                self.problem.solve(solver=c.solver)
            status = str(self.problem.status)
        except cp.error.SolverError as exc:
            return Trajectory(
                "solver_error",
                t_f,
                solve_time_s=time.perf_counter() - t0,
                message=str(exc).splitlines()[0],
            )
        elapsed = time.perf_counter() - t0
        if status != "optimal" or self.r.value is None:
            return Trajectory(
                status,
                t_f,
                solve_time_s=elapsed,
                message=f"solver status {status} at t_f = {t_f:.2f} s",
            )
        m = np.exp(np.asarray(self.z.value))
        acceleration = np.asarray(self.u.value) * ACCEL
        thrust = acceleration * m[:n, None]
        return Trajectory(
            "optimal",
            t_f,
            t,
            np.asarray(self.r.value) * LENGTH_M,
            np.asarray(self.v.value) * SPEED,
            m,
            thrust,
            fuel_kg=float(mass - m[-1]),
            solve_time_s=elapsed,
            acceleration=acceleration,
        )
