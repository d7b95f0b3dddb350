"""Configuration of the powered-descent environment (docs/environment.md) and its scenario presets.

Every constant of the environment lives in :class:`EnvConfig`, a frozen dataclass that
validates itself on construction. Scenario presets are plain dictionaries of overrides, so
``make_config("disturbed", tmax_xy_n=11_000.0)`` is a chapter-6 environment with a different
lateral thrust.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal

Vec3 = tuple[float, float, float]

ObservationType = Literal["shaped", "raw"]
TargetProfile = Literal["heuristic", "polynomial"]

#: Table A.1: per axis (c_i1, c_i2, c_i3) of v_targ_i = c_i3 r_i^3 + c_i2 r_i^2 + c_i1 r_i.
TABLE_A1_COEFFS = (
    (-3.199e-2, -4.688e-6, 0.0),
    (-6.153e-2, 1.459e-6, 4.399e-8),
    (-6.796e-2, 1.582e-5, 0.0),
)
InitDistribution = Literal["uniform", "normal"]

#: Thrust magnitude limit of chapter 5 (Table 5.1), newtons.
RHO_2_N = 19_200.0
#: Largest lateral thrust compatible with rho_2 and a 12 kN vertical thrust (§5.4.2).
TMAX_XY_CH5_N = math.sqrt((RHO_2_N**2 - 12_000.0**2) / 2.0)


class ConfigError(ValueError):
    """An invalid configuration value; the message names the field and what is allowed."""


def _vec3(value: Any, name: str) -> Vec3:
    try:
        items = tuple(float(v) for v in value)
    except TypeError:
        items = (float(value),) * 3
    except ValueError as exc:
        raise ConfigError(f"{name}: expected three numbers, got {value!r}") from exc
    if len(items) != 3:
        raise ConfigError(f"{name}: expected three numbers, got {len(items)} ({value!r})")
    return (items[0], items[1], items[2])


@dataclass(frozen=True)
class EnvConfig:
    """Every constant of the 3-DOF Mars powered-descent environment.

    Units are SI and appear in field names. Vector fields accept a scalar (same value on
    every axis) or three numbers and are stored as tuples.
    """

    # --- dynamics (Eq. 4.1-4.3) ---
    gravity_mps2: Vec3 = (0.0, 0.0, -3.7114)
    """Gravitational acceleration of Mars, surface-fixed frame."""
    isp_s: float = 210.0
    """Specific impulse of the engine."""
    g_ref_mps2: float = 9.81
    """Reference gravity for the fuel rate alpha_T = 1 / (Isp g_ref)."""
    dt_s: float = 0.2
    """Control interval; thrust is held constant over it."""
    substeps: int = 4
    """RK4 substeps per control interval (4 x 0.05 s)."""
    max_steps: int = 500
    """Episodes are truncated after this many control steps."""

    # --- disturbance force (§6.3.1, Table 6.6) ---
    disturbance_mean_n: Vec3 = (0.0, 0.0, 0.0)
    """Mean of the disturbance force per axis."""
    disturbance_std_n: Vec3 = (0.0, 0.0, 0.0)
    """Standard deviation of the disturbance force per axis (0 disables the draw)."""
    disturbance_interval_s: float = 1.0
    """Disturbance samples are drawn this often and linearly interpolated in between."""

    # --- initial state (Table 4.1 uniform; Table 6.6 normal) ---
    init_distribution: InitDistribution = "uniform"
    """``uniform`` uses the *_low/*_high bounds, ``normal`` the *_mean/*_std fields."""
    init_position_low_m: Vec3 = (0.0, -1000.0, 2300.0)
    init_position_high_m: Vec3 = (2000.0, 1000.0, 2400.0)
    init_velocity_low_mps: Vec3 = (-70.0, -30.0, -90.0)
    init_velocity_high_mps: Vec3 = (-10.0, 30.0, -70.0)
    init_mass_low_kg: float = 1900.0
    init_mass_high_kg: float = 2100.0
    init_position_mean_m: Vec3 = (1800.0, -900.0, 2390.0)
    init_position_std_m: Vec3 = (5.0, 5.0, 5.0)
    init_velocity_mean_mps: Vec3 = (-60.0, -25.0, -85.0)
    init_velocity_std_mps: Vec3 = (1.67, 1.67, 1.67)
    init_mass_mean_kg: float = 2000.0
    init_mass_std_kg: float = 0.0

    # --- actions (§4.2.4, §5.4.2) ---
    n_levels: tuple[int, int, int] = (3, 3, 3)
    """Discrete thrust levels per axis; action = i_x * n_y * n_z + i_y * n_z + i_z."""
    tmax_xy_n: float = 5_000.0
    """Largest lateral thrust (x and y); levels are linspace(-tmax, tmax, n)."""
    tz_max_n: float = 12_000.0
    """Largest vertical thrust; vertical levels run from 0 to this value."""
    tz_mid_n: float | None = None
    """Vertical thrust at the middle level (None: 0.5 * tz_max_n)."""
    thrust_norm_n: float | None = None
    """F_T^max of Eq. 4.4 (None: the largest magnitude the action space can command)."""

    # --- reward (Eq. 4.4-4.11, Table 4.2) ---
    alpha: float = -0.01
    beta: float = -0.05
    eta: float = 0.01
    kappa: float = 10.0
    r_lim_m: float = 5.0
    v_lim_mps: float = 2.0
    gs_lim_deg: float = 0.0
    """Glideslope limit of the success condition, degrees above the horizontal."""
    tau1_s: float = 20.0
    tau2_s: float = 100.0
    target_altitude_m: float = 15.0
    """Altitude of the aim point of v_targ above the target (Eq. 4.9)."""
    vhat_offset_high_mps: float = 2.0
    """Descent rate subtracted in v_hat above the aim altitude (Eq. 4.10)."""
    vhat_offset_low_mps: float = 1.0
    """Descent rate subtracted in v_hat below the aim altitude (Eq. 4.10)."""
    norm_eps: float = 1e-6
    """Guard of the divisions by ||r_hat|| and ||v_hat||."""
    target_velocity_profile: TargetProfile = "heuristic"
    """``heuristic``: v_targ of Eq. 4.6-4.11; ``polynomial``: Eq. A.1 per axis with
    ``target_velocity_coeffs`` (Appendix A)."""
    target_velocity_coeffs: tuple[tuple[float, ...], ...] = TABLE_A1_COEFFS
    """Per axis x, y, z: (c_1, c_2, c_3, ...) of v_targ_i = sum_d c_d r_i^d (no constant)."""

    # --- observations and termination ---
    observation: ObservationType = "shaped"
    """``shaped`` (Eq. 4.12) or ``raw`` (Eq. 4.13)."""
    raw_scale: tuple[float, ...] = (0.01, 0.01, 0.01, 0.1, 0.1, 0.1, 0.005)
    """Scale of the raw observation (Eq. 4.14)."""
    handover_altitude_m: float | None = None
    """Terminate at r_z <= h for a terminal-descent controller (§6.3.3); None disables."""

    _vector_fields = (
        "gravity_mps2",
        "disturbance_mean_n",
        "disturbance_std_n",
        "init_position_low_m",
        "init_position_high_m",
        "init_velocity_low_mps",
        "init_velocity_high_mps",
        "init_position_mean_m",
        "init_position_std_m",
        "init_velocity_mean_mps",
        "init_velocity_std_mps",
    )

    def __post_init__(self) -> None:
        for name in self._vector_fields:
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        # TOML and JSON give lists; store tuples so the config stays hashable.
        if isinstance(self.n_levels, list | tuple):
            object.__setattr__(self, "n_levels", tuple(self.n_levels))
        elif isinstance(self.n_levels, int):
            object.__setattr__(self, "n_levels", (self.n_levels,) * 3)
        if isinstance(self.target_velocity_coeffs, list | tuple) and not isinstance(
            self.target_velocity_coeffs, str
        ):
            try:
                coeffs = tuple(
                    tuple(float(c) for c in axis) for axis in self.target_velocity_coeffs
                )
            except (TypeError, ValueError):
                raise ConfigError(
                    f"target_velocity_coeffs = {self.target_velocity_coeffs!r} is invalid; "
                    "allowed: three sequences of numbers (x, y, z)"
                ) from None
            object.__setattr__(self, "target_velocity_coeffs", coeffs)
        if isinstance(self.raw_scale, list | tuple):
            object.__setattr__(self, "raw_scale", tuple(float(s) for s in self.raw_scale))
        _validate(self)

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

    def replace(self, **overrides: Any) -> EnvConfig:
        """A copy with some fields changed; unknown fields are an error naming them."""
        return dataclasses.replace(self, **_check_names(overrides))

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> EnvConfig:
        return cls(**_check_names(dict(data)))


def _check_names(overrides: dict[str, Any]) -> dict[str, Any]:
    allowed = {f.name for f in dataclasses.fields(EnvConfig)}
    unknown = sorted(set(overrides) - allowed)
    if unknown:
        raise ConfigError(
            f"unknown environment field(s) {unknown}; allowed fields: {sorted(allowed)}"
        )
    return overrides


def _require(ok: bool, name: str, value: Any, allowed: str) -> None:
    if not ok:
        raise ConfigError(f"{name} = {value!r} is invalid; allowed: {allowed}")


def _finite(x: float) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _validate(c: EnvConfig) -> None:
    positive = ("isp_s", "g_ref_mps2", "dt_s", "disturbance_interval_s", "tz_max_n")
    for name in positive:
        v = getattr(c, name)
        _require(_finite(v) and v > 0, name, v, "a finite number > 0")
    for name in ("tmax_xy_n", "r_lim_m", "v_lim_mps", "tau1_s", "tau2_s", "norm_eps"):
        v = getattr(c, name)
        _require(_finite(v) and v >= 0, name, v, "a finite number >= 0")
    for name in ("tau1_s", "tau2_s", "norm_eps"):
        v = getattr(c, name)
        _require(v > 0, name, v, "a finite number > 0")
    for name in ("alpha", "beta", "eta", "kappa", "target_altitude_m"):
        v = getattr(c, name)
        _require(_finite(v), name, v, "a finite number")
    for name in ("vhat_offset_high_mps", "vhat_offset_low_mps"):
        v = getattr(c, name)
        _require(_finite(v), name, v, "a finite number")
    for name in ("substeps", "max_steps"):
        v = getattr(c, name)
        _require(isinstance(v, int) and not isinstance(v, bool) and v >= 1, name, v, "int >= 1")
    for name in EnvConfig._vector_fields:
        v = getattr(c, name)
        _require(all(math.isfinite(x) for x in v), name, v, "three finite numbers")
    for name in ("disturbance_std_n", "init_position_std_m", "init_velocity_std_mps"):
        v = getattr(c, name)
        _require(all(x >= 0 for x in v), name, v, "three numbers >= 0")
    _require(
        c.init_distribution in ("uniform", "normal"),
        "init_distribution",
        c.init_distribution,
        "'uniform' or 'normal'",
    )
    for lo, hi in (
        ("init_position_low_m", "init_position_high_m"),
        ("init_velocity_low_mps", "init_velocity_high_mps"),
    ):
        a, b = getattr(c, lo), getattr(c, hi)
        _require(all(x <= y for x, y in zip(a, b, strict=True)), lo, a, f"<= {hi} = {b}")
    for name in ("init_mass_low_kg", "init_mass_mean_kg"):
        v = getattr(c, name)
        _require(_finite(v) and v > 0, name, v, "a finite mass > 0 kg")
    _require(
        _finite(c.init_mass_high_kg) and c.init_mass_high_kg >= c.init_mass_low_kg,
        "init_mass_high_kg",
        c.init_mass_high_kg,
        f">= init_mass_low_kg = {c.init_mass_low_kg}",
    )
    _require(
        _finite(c.init_mass_std_kg) and c.init_mass_std_kg >= 0,
        "init_mass_std_kg",
        c.init_mass_std_kg,
        "a finite number >= 0",
    )
    levels = c.n_levels
    _require(
        isinstance(levels, tuple)
        and len(levels) == 3
        and all(isinstance(n, int) and not isinstance(n, bool) and n >= 2 for n in levels),
        "n_levels",
        levels,
        "three integers >= 2 (levels in x, y, z)",
    )
    if c.tz_mid_n is not None:
        _require(
            _finite(c.tz_mid_n) and 0 < c.tz_mid_n < c.tz_max_n,
            "tz_mid_n",
            c.tz_mid_n,
            f"None or a number in (0, tz_max_n = {c.tz_max_n})",
        )
    if c.thrust_norm_n is not None:
        _require(
            _finite(c.thrust_norm_n) and c.thrust_norm_n > 0,
            "thrust_norm_n",
            c.thrust_norm_n,
            "None or a finite number > 0",
        )
    _require(
        _finite(c.gs_lim_deg) and 0 <= c.gs_lim_deg < 90,
        "gs_lim_deg",
        c.gs_lim_deg,
        "a number in [0, 90)",
    )
    _require(c.observation in ("shaped", "raw"), "observation", c.observation, "'shaped' or 'raw'")
    _require(
        c.target_velocity_profile in ("heuristic", "polynomial"),
        "target_velocity_profile",
        c.target_velocity_profile,
        "'heuristic' or 'polynomial'",
    )
    coeffs = c.target_velocity_coeffs
    _require(
        isinstance(coeffs, tuple)
        and len(coeffs) == 3
        and all(
            isinstance(axis, tuple) and len(axis) >= 1 and all(math.isfinite(x) for x in axis)
            for axis in coeffs
        ),
        "target_velocity_coeffs",
        coeffs,
        "three non-empty sequences of finite numbers (x, y, z), each (c_1, c_2, ...)",
    )
    _require(
        len(c.raw_scale) == 7 and all(_finite(float(s)) for s in c.raw_scale),
        "raw_scale",
        c.raw_scale,
        "seven finite numbers",
    )
    if c.handover_altitude_m is not None:
        _require(
            _finite(c.handover_altitude_m) and c.handover_altitude_m >= 0,
            "handover_altitude_m",
            c.handover_altitude_m,
            "None or a finite altitude >= 0 m",
        )
    # A full episode at full thrust must not burn more than the lightest lander weighs.
    lightest = (
        c.init_mass_low_kg
        if c.init_distribution == "uniform"
        else c.init_mass_mean_kg - 5 * c.init_mass_std_kg
    )
    burn = c.alpha_t * c.max_thrust_norm_n * c.dt_s * c.max_steps
    if c.thrust_norm_n is None:
        _require(
            burn < lightest,
            "max_steps",
            c.max_steps,
            f"a horizon whose full-thrust burn ({burn:.0f} kg) stays below the lightest "
            f"initial mass ({lightest:.0f} kg)",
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
    "RHO_2_N",
    "SCENARIOS",
    "TABLE_A1_COEFFS",
    "TMAX_XY_CH5_N",
    "ConfigError",
    "EnvConfig",
    "make_config",
]
