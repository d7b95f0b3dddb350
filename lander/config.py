"""Configuration of the powered-descent environment (docs/environment.md) and its scenario presets.

Every constant of the environment lives in :class:`EnvConfig`, a frozen configuration
(:mod:`lander.configmodel`) that validates itself on construction. Scenario presets are
plain dictionaries of overrides, so ``make_config("disturbed", tmax_xy_n=11_000.0)`` is a
chapter-6 environment with a different lateral thrust.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field, model_validator

from lander.configmodel import (
    Allowed,
    ConfigError,
    ConfigModel,
    Count,
    Finite,
    NonNegative,
    Positive,
    as_float_tuple,
    as_tuple,
    require,
)
from lander.vocabulary import THESIS_DEFINITIONS_SCHEME

Vec3 = tuple[float, float, float]

ObservationType = Literal["shaped", "raw"]
TargetProfile = Literal["heuristic", "polynomial"]

#: Table A.1: per axis (c_i1, c_i2, c_i3) of v_targ_i = c_i3 r_i^3 + c_i2 r_i^2 + c_i1 r_i.
TABLE_A1_COEFFS = (
    (-3.199e-2, -4.688e-6, 0.0),
    (-6.153e-2, 1.459e-6, 4.399e-8),
    (-6.796e-2, 1.582e-5, 0.0),
)
#: Where Eq. A.1 was fitted: the box of the 33 initial states of the optimal trajectories
#: (x 1-2 km, y -1 to 1 km, 2.4 km up) and the pad, x widened to +-2 km (inward there).
#: Outside it the fit turns outward (y beyond about +-1.17 km, z above 4.3 km).
TABLE_A1_BOUNDS_M = ((-2000.0, 2000.0), (-1000.0, 1000.0), (0.0, 2400.0))
InitDistribution = Literal["uniform", "normal"]

#: Thrust magnitude limit of chapter 5 (Table 5.1), newtons.
RHO_2_N = 19_200.0
#: Largest lateral thrust compatible with rho_2 and a 12 kN vertical thrust (§5.4.2).
TMAX_XY_CH5_N = math.sqrt((RHO_2_N**2 - 12_000.0**2) / 2.0)


def _per_axis(value: Any) -> Any:
    """One number for every axis, or three numbers (a list in TOML and JSON)."""
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (float(value),) * 3
    return as_float_tuple(value)


def _levels(value: Any) -> Any:
    if isinstance(value, int) and not isinstance(value, bool):
        return (value,) * 3
    return as_tuple(value)


def _coeffs(value: Any) -> Any:
    axes = as_tuple(value)
    return tuple(as_float_tuple(a) for a in axes) if isinstance(axes, tuple) else axes


_FiniteItem = Annotated[float, Field(allow_inf_nan=False)]
_NonNegativeItem = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Axes = Annotated[
    tuple[_FiniteItem, _FiniteItem, _FiniteItem],
    BeforeValidator(_per_axis),
    Allowed("three finite numbers (x, y, z), or one for every axis"),
]
NonNegativeAxes = Annotated[
    tuple[_NonNegativeItem, _NonNegativeItem, _NonNegativeItem],
    BeforeValidator(_per_axis),
    Allowed("three numbers >= 0 (x, y, z), or one for every axis"),
]
_Level = Annotated[int, Field(ge=2)]
Mass = Annotated[float, Field(gt=0, allow_inf_nan=False), Allowed("a finite mass > 0 kg")]


class EnvConfig(ConfigModel):
    """Every constant of the 3-DOF Mars powered-descent environment.

    Units are SI and appear in field names. Vector fields accept a scalar (same value on
    every axis) or three numbers and are stored as tuples.
    """

    config_label = "environment"

    # --- dynamics (Eq. 4.1-4.3) ---
    gravity_mps2: Axes = (0.0, 0.0, -3.7114)
    """Gravitational acceleration of Mars, surface-fixed frame."""
    isp_s: Positive = 210.0
    """Specific impulse of the engine."""
    g_ref_mps2: Positive = 9.81
    """Reference gravity for the fuel rate alpha_T = 1 / (Isp g_ref)."""
    dt_s: Positive = 0.2
    """Control interval; thrust is held constant over it."""
    substeps: Count = 4
    """RK4 substeps per control interval (4 x 0.05 s)."""
    max_steps: Count = 500
    """Episodes are truncated after this many control steps."""

    # --- disturbance force (§6.3.1, Table 6.6) ---
    disturbance_mean_n: Axes = (0.0, 0.0, 0.0)
    """Mean of the disturbance force per axis."""
    disturbance_std_n: NonNegativeAxes = (0.0, 0.0, 0.0)
    """Standard deviation of the disturbance force per axis (0 disables the draw)."""
    disturbance_interval_s: Positive = 1.0
    """Disturbance samples are drawn this often and linearly interpolated in between."""

    # --- initial state (Table 4.1 uniform; Table 6.6 normal) ---
    init_distribution: InitDistribution = "uniform"
    """``uniform`` uses the *_low/*_high bounds, ``normal`` the *_mean/*_std fields."""
    init_position_low_m: Axes = (0.0, -1000.0, 2300.0)
    init_position_high_m: Axes = (2000.0, 1000.0, 2400.0)
    init_velocity_low_mps: Axes = (-70.0, -30.0, -90.0)
    init_velocity_high_mps: Axes = (-10.0, 30.0, -70.0)
    init_mass_low_kg: Mass = 1900.0
    init_mass_high_kg: Finite = 2100.0
    init_position_mean_m: Axes = (1800.0, -900.0, 2390.0)
    init_position_std_m: NonNegativeAxes = (5.0, 5.0, 5.0)
    init_velocity_mean_mps: Axes = (-60.0, -25.0, -85.0)
    init_velocity_std_mps: NonNegativeAxes = (1.67, 1.67, 1.67)
    init_mass_mean_kg: Mass = 2000.0
    init_mass_std_kg: NonNegative = 0.0

    # --- actions (§4.2.4, §5.4.2) ---
    n_levels: Annotated[
        tuple[_Level, _Level, _Level],
        BeforeValidator(_levels),
        Allowed("three integers >= 2 (levels in x, y, z)"),
    ] = (3, 3, 3)
    """Discrete thrust levels per axis; action = i_x * n_y * n_z + i_y * n_z + i_z."""
    tmax_xy_n: NonNegative = 5_000.0
    """Largest lateral thrust (x and y); levels are linspace(-tmax, tmax, n)."""
    tz_max_n: Positive = 12_000.0
    """Largest vertical thrust; vertical levels run from 0 to this value."""
    tz_mid_n: Annotated[Finite | None, Allowed("None or a number in (0, tz_max_n)")] = None
    """Vertical thrust at the middle level (None: 0.5 * tz_max_n)."""
    thrust_norm_n: Annotated[Positive | None, Allowed("None or a finite number > 0")] = None
    """F_T^max of Eq. 4.4 (None: the largest magnitude the action space can command)."""

    # --- reward (Eq. 4.4-4.11, Table 4.2) ---
    alpha: Finite = -0.01
    beta: Finite = -0.05
    eta: Finite = 0.01
    kappa: Finite = 10.0
    r_lim_m: NonNegative = 5.0
    v_lim_mps: NonNegative = 2.0
    gs_lim_deg: Annotated[
        float, Field(ge=0, lt=90, allow_inf_nan=False), Allowed("a number in [0, 90)")
    ] = 0.0
    """Glideslope limit of the success condition, degrees above the horizontal."""
    gs_floor_m: NonNegative = 15.0
    """Lowest altitude whose states the glideslope of Eq. 4.5 ranges over: the minimum is
    taken over the states t = 0 .. T-1 at or above it (docs/decisions.md, "The glideslope's
    floor"). 0 takes every state, Eq. 4.5 as written; the default is the aim altitude of
    v_targ (15 m), below which the target velocity is vertical."""
    tau1_s: Positive = 20.0
    tau2_s: Positive = 100.0
    target_altitude_m: Finite = 15.0
    """Altitude of the aim point of v_targ above the target (Eq. 4.9)."""
    vhat_offset_high_mps: Finite = 2.0
    """Descent rate subtracted in v_hat above the aim altitude (Eq. 4.10)."""
    vhat_offset_low_mps: Finite = 1.0
    """Descent rate subtracted in v_hat below the aim altitude (Eq. 4.10)."""
    norm_eps: Positive = 1e-6
    """Guard of the divisions by ||r_hat|| and ||v_hat||."""
    target_velocity_profile: TargetProfile = "heuristic"
    """``heuristic``: v_targ of Eq. 4.6-4.11; ``polynomial``: Eq. A.1 per axis with
    ``target_velocity_coeffs`` (Appendix A)."""
    target_velocity_coeffs: Annotated[
        tuple[
            Annotated[tuple[_FiniteItem, ...], Field(min_length=1)],
            Annotated[tuple[_FiniteItem, ...], Field(min_length=1)],
            Annotated[tuple[_FiniteItem, ...], Field(min_length=1)],
        ],
        BeforeValidator(_coeffs),
        Allowed("three non-empty sequences of finite numbers (x, y, z), each (c_1, c_2, ...)"),
    ] = TABLE_A1_COEFFS
    """Per axis x, y, z: (c_1, c_2, c_3, ...) of v_targ_i = sum_d c_d r_i^d (no constant)."""
    target_velocity_bounds_m: Annotated[
        tuple[
            tuple[_FiniteItem, _FiniteItem],
            tuple[_FiniteItem, _FiniteItem],
            tuple[_FiniteItem, _FiniteItem],
        ]
        | None,
        BeforeValidator(_coeffs),
        Allowed("None or three (low, high) pairs of finite numbers (x, y, z), low < high"),
    ] = None
    """Per axis x, y, z: the (low, high) range of r_i the polynomial is evaluated over; a
    position outside it takes the value at the nearer end (docs/decisions.md, "Appendix A's
    target velocity, bounded"). None: unbounded."""

    # --- observations and termination ---
    observation: ObservationType = "shaped"
    """``shaped`` (Eq. 4.12) or ``raw`` (Eq. 4.13)."""
    raw_scale: Annotated[
        tuple[_FiniteItem, ...],
        BeforeValidator(as_float_tuple),
        Field(min_length=7, max_length=7),
        Allowed("seven finite numbers"),
    ] = (0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005)
    """Scale of the raw observation (Eq. 4.14)."""
    handover_altitude_m: Annotated[
        NonNegative | None, Allowed("None or a finite altitude >= 0 m")
    ] = None
    """Terminate at r_z <= h for a terminal-descent controller (§6.3.3); None disables."""

    @model_validator(mode="after")
    def _consistent(self) -> EnvConfig:
        for lo, hi in (
            ("init_position_low_m", "init_position_high_m"),
            ("init_velocity_low_mps", "init_velocity_high_mps"),
        ):
            a, b = getattr(self, lo), getattr(self, hi)
            require(all(x <= y for x, y in zip(a, b, strict=True)), lo, a, f"<= {hi} = {b}")
        require(
            self.init_mass_high_kg >= self.init_mass_low_kg,
            "init_mass_high_kg",
            self.init_mass_high_kg,
            f">= init_mass_low_kg = {self.init_mass_low_kg}",
        )
        for axis, pair in zip("xyz", self.target_velocity_bounds_m or (), strict=False):
            require(
                pair[0] < pair[1],
                "target_velocity_bounds_m",
                self.target_velocity_bounds_m,
                f"a low below its high on every axis ({axis}: {pair[0]} >= {pair[1]})",
            )
        if self.tz_mid_n is not None:
            require(
                0 < self.tz_mid_n < self.tz_max_n,
                "tz_mid_n",
                self.tz_mid_n,
                f"None or a number in (0, tz_max_n = {self.tz_max_n})",
            )
        # A full episode at full thrust must not burn more than the lightest lander weighs.
        lightest = (
            self.init_mass_low_kg
            if self.init_distribution == "uniform"
            else self.init_mass_mean_kg - 5 * self.init_mass_std_kg
        )
        burn = self.alpha_t * self.max_thrust_norm_n * self.dt_s * self.max_steps
        if self.thrust_norm_n is None:
            require(
                burn < lightest,
                "max_steps",
                self.max_steps,
                f"a horizon whose full-thrust burn ({burn:.0f} kg) stays below the lightest "
                f"initial mass ({lightest:.0f} kg)",
            )
        return self

    # --- derived quantities ---
    @functools.cached_property
    def alpha_t(self) -> float:
        """Fuel consumption rate alpha_T = 1 / (Isp g_ref), kg per newton-second."""
        return 1.0 / (self.isp_s * self.g_ref_mps2)

    @functools.cached_property
    def tz_mid(self) -> float:
        return 0.5 * self.tz_max_n if self.tz_mid_n is None else self.tz_mid_n

    @functools.cached_property
    def max_thrust_norm_n(self) -> float:
        """F_T^max: the largest thrust magnitude the action space can command (decision)."""
        if self.thrust_norm_n is not None:
            return self.thrust_norm_n
        return math.sqrt(2.0 * self.tmax_xy_n**2 + self.tz_max_n**2)

    @functools.cached_property
    def n_actions(self) -> int:
        return self.n_levels[0] * self.n_levels[1] * self.n_levels[2]

    @functools.cached_property
    def obs_dim(self) -> int:
        return 5 if self.observation == "shaped" else 7

    @functools.cached_property
    def disturbed(self) -> bool:
        return any(s > 0 for s in self.disturbance_std_n) or any(
            m != 0 for m in self.disturbance_mean_n
        )


# ---------------------------------------------------------------------------- scenarios

_CH5 = {"gs_lim_deg": 30.0, "tmax_xy_n": TMAX_XY_CH5_N}

SCENARIOS: dict[str, dict[str, Any]] = {
    # Chapter 4: no disturbance, no glideslope constraint, the 5 kN starting thrust.
    "nominal": {"gs_lim_deg": 0.0, "tmax_xy_n": 5_000.0},
    # Chapter 5: demonstrations need the glideslope limit and rho_2-compatible thrust.
    "demonstrations": dict(_CH5),
    # Chapter 6 (§6.3.1): chapter 5 plus N(0, 100 N) disturbances on every axis.
    "disturbed": {**_CH5, "disturbance_mean_n": 0.0, "disturbance_std_n": 100.0},
    # Chapter 6 (§6.3.4, Table 6.6): new initial state and N(-500, 100 N) disturbances.
    "changed": {
        **_CH5,
        "disturbance_mean_n": -500.0,
        "disturbance_std_n": 100.0,
        "init_distribution": "normal",
        "init_position_mean_m": (1800.0, -900.0, 2390.0),
        "init_position_std_m": 5.0,
        "init_velocity_mean_mps": (-60.0, -25.0, -85.0),
        "init_velocity_std_mps": 1.67,
        "init_mass_mean_kg": 2000.0,
        "init_mass_std_kg": 0.0,
    },
}


# Appendix A (Table A.2, §A.2): a polynomial target velocity, raw state, 7 x 7 x 3 actions.
SCENARIOS["appendix-a"] = {
    "gs_lim_deg": 0.0,
    "disturbance_mean_n": 0.0,
    "disturbance_std_n": 100.0,
    "init_position_low_m": (400.0, -1100.0, 2400.0),
    "init_position_high_m": (1100.0, 1100.0, 2600.0),
    "init_velocity_low_mps": (-75.0, -35.0, -95.0),
    "init_velocity_high_mps": (-5.0, 35.0, -65.0),
    "init_mass_low_kg": 2000.0,
    "init_mass_high_kg": 2000.0,
    "observation": "raw",
    "n_levels": (7, 7, 3),
    "tmax_xy_n": 10_000.0,
    "tz_max_n": 13_000.0,
    "target_velocity_profile": "polynomial",
    "target_velocity_coeffs": TABLE_A1_COEFFS,
    "target_velocity_bounds_m": TABLE_A1_BOUNDS_M,
}

#: §A.3: the fixed initial state of the Appendix A test episodes (disturbances only).
APPENDIX_A_TEST_STATE = {
    "init_distribution": "normal",
    "init_position_mean_m": (1000.0, 1000.0, 2500.0),
    "init_position_std_m": 0.0,
    "init_velocity_mean_mps": (-60.0, 30.0, -90.0),
    "init_velocity_std_mps": 0.0,
    "init_mass_mean_kg": 2000.0,
    "init_mass_std_kg": 0.0,
}


#: The fields added with scheme 4 (:data:`lander.vocabulary.THESIS_DEFINITIONS_SCHEME`),
#: at the values that give an earlier environment's numbers.
BEFORE_THESIS_DEFINITIONS: dict[str, Any] = {"gs_floor_m": 0.0, "target_velocity_bounds_m": None}


def stored_env(data: Mapping[str, Any], scheme: int | None = None) -> EnvConfig:
    """The environment of a stored record (``EnvConfig.to_dict`` form).

    A record written before a field existed lacks it and takes the value that reproduces
    it (:data:`BEFORE_THESIS_DEFINITIONS`); so does the environment of an experiment of a
    ``scheme`` before the thesis's definitions, whose tasks today's code rebuilds from its
    spec with today's defaults, so that a stored study resumes to its own numbers.
    """
    old = scheme is not None and scheme < THESIS_DEFINITIONS_SCHEME
    return EnvConfig.from_dict(
        {**BEFORE_THESIS_DEFINITIONS, **data, **(BEFORE_THESIS_DEFINITIONS if old else {})}
    )


def make_config(scenario: str = "nominal", **overrides: Any) -> EnvConfig:
    """The configuration of a named scenario with any field overridden.

    Args:
        scenario: one of :data:`SCENARIOS` (``nominal``, ``demonstrations``, ``disturbed``,
            ``changed``, ``appendix-a``).
        **overrides: any :class:`EnvConfig` field.

    Raises:
        ConfigError: for an unknown scenario or field, or an invalid value.
    """
    if scenario not in SCENARIOS:
        raise ConfigError(f"scenario = {scenario!r} is unknown; allowed: {sorted(SCENARIOS)}")
    return EnvConfig.from_dict({**SCENARIOS[scenario], **overrides})


__all__ = [
    "APPENDIX_A_TEST_STATE",
    "BEFORE_THESIS_DEFINITIONS",
    "RHO_2_N",
    "SCENARIOS",
    "TABLE_A1_BOUNDS_M",
    "TABLE_A1_COEFFS",
    "TMAX_XY_CH5_N",
    "ConfigError",
    "EnvConfig",
    "make_config",
    "stored_env",
]
