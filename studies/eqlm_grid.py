"""The chapter-6 grid (§6.3.2): P pretraining runs x I initialisations x S update seeds.

Pretraining runs (DQN with demonstrations) are trained once and stored as MLflow runs
whose artifact ``pretrained.pt`` holds the networks and a sample of each run's replay
memory. Every cell (pretrain p, init i, seed s) is an EQLM agent that runs E online
training episodes and then T test episodes with online updates, and records its summary
metrics on its own MLflow run (tags ``pretrain``, ``init``, ``seed``; parent: the init
run, whose parent is the pretrain run). Re-running skips the pretraining runs and cells
that already finished.

This module holds the grid's spec and its summary of a cell's test episodes; the study
kind is :class:`studies.kinds.eqlm_grid.GridKind`, its units
:mod:`studies.kinds.eqlm_tasks`, and :func:`run_grid` runs it on the engine.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from lander.stats import reward_hacking
from lander.vocabulary import (
    EPISODE_COUNT,
    GLIDESLOPE_OK,
    GLIDESLOPE_RATE,
    SUCCESS,
    SUCCESS_RATE,
    TERMINAL_METRICS,
)
from studies.errors import StudyError
from studies.spec import SpecError, format_validation_errors, read_toml


class _M(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class PretrainSpec(_M):
    preset: str = "pretraining"
    scenario: str = "disturbed"
    overrides: dict[str, Any] = Field(default_factory=dict)
    env_overrides: dict[str, Any] = Field(default_factory=dict)
    runs: int = Field(8, ge=1)
    episodes: int = Field(10_000, ge=1)
    demos: str | None = None


class EQLMSpec(_M):
    init: Literal["regularised", "thesis"] = "regularised"
    gamma_bar: float = Field(1e-3, gt=0)
    n_init: int = Field(1000, ge=1)
    n_step: int = Field(4, ge=1)
    k_agent: int = Field(18, ge=0)
    k_random: int = Field(18, ge=0)


class GridSpec(_M):
    name: str = Field(min_length=1, pattern=r"^[A-Za-z0-9_.\-]+$")
    kind: Literal["eqlm-grid"]
    pretrain: PretrainSpec = PretrainSpec()
    eqlm: EQLMSpec = EQLMSpec()
    inits: int = Field(8, ge=1)
    seeds: int = Field(8, ge=1)
    eqlm_episodes: int = Field(500, ge=1)
    test_episodes: int = Field(500, ge=1)
    cells_per_task: int = Field(8, ge=1)
    """Agents per Ray task; 8 ran fastest per agent here (benchmarks/grid_throughput.py)."""
    threads_per_task: int = Field(1, ge=1)
    tracking_uri: str | None = None


def summarise(frame: Any) -> dict[str, float]:
    """A cell's summary of its test episodes: mean and max of the terminal states, and the
    success and glideslope rates (what `lander pareto` and the report read)."""
    out = {
        f"{stat}_{k}": float(getattr(frame[k], stat)())
        for k in TERMINAL_METRICS
        for stat in ("mean", "max")
    }
    out[SUCCESS_RATE] = float(frame[SUCCESS].mean())
    out[GLIDESLOPE_RATE] = float(frame[GLIDESLOPE_OK].mean())
    # The reward-hacking counts of every test table (read back by the report).
    out.update({k: float(v) for k, v in reward_hacking(frame).items()})
    out[EPISODE_COUNT] = float(len(frame))
    return out


def parse_grid_spec(data: dict[str, Any], source: str = "<spec>") -> GridSpec:
    try:
        spec = GridSpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_errors(source, exc, GridSpec)) from None
    from agents.config import PRESETS

    if spec.pretrain.preset not in PRESETS:
        raise SpecError(
            f"{source}: pretrain.preset: {spec.pretrain.preset!r} is not a DQN "
            f"preset; allowed: {sorted(PRESETS)}"
        )
    # Build what the pretraining task will build, so that a bad override is refused here,
    # before anything is written, and not inside a Ray task.
    from agents.config import get_preset
    from lander.config import SCENARIOS, make_config

    p = spec.pretrain
    if p.scenario not in SCENARIOS:
        raise SpecError(
            f"{source}: pretrain.scenario: {p.scenario!r} is unknown; allowed: {sorted(SCENARIOS)}"
        )
    for field, build in (
        ("pretrain.env_overrides", lambda: make_config(p.scenario, **p.env_overrides)),
        ("pretrain.overrides", lambda: get_preset(p.preset, **p.overrides)),
    ):
        try:
            build()
        except (TypeError, ValueError) as exc:
            raise SpecError(f"{source}: {field}: {exc}") from None
    return spec


def load_grid_spec(path: str | Path) -> GridSpec:
    """Read and validate an eqlm-grid spec; errors name the file and the field."""
    return parse_grid_spec(read_toml(path), str(path))


def check_refine(spec: GridSpec, refine: tuple[int, int] | None, extra_seeds: int) -> None:
    """Raise a one-line :class:`StudyError` unless ``refine`` names a cell of the grid."""
    if refine is None:
        return
    p, i = refine
    if not (0 <= p < spec.pretrain.runs and 0 <= i < spec.inits):
        raise StudyError(
            f"--refine {p},{i}: no such (pretrain, init) pair in grid {spec.name!r}; "
            f"pretrain in 0..{spec.pretrain.runs - 1}, init in 0..{spec.inits - 1}"
        )
    if extra_seeds < 1:
        raise StudyError(f"--extra-seeds {extra_seeds}: must be >= 1")


Progress = Callable[[str, int, int], None]
"""``progress(phase, done, total)``: phase ``"pretrain"`` counts pretraining episodes
(summed over the runs being trained), phase ``"cells"`` counts finished cells."""


def run_grid(
    spec: GridSpec,
    tracking_uri: str,
    root: Path,
    ray_address: str | None = None,
    progress: Progress | None = None,
    refine: tuple[int, int] | None = None,
    extra_seeds: int = 32,
) -> dict[str, Any]:
    """Run (or finish) the grid on the engine; returns counts and where the runs are.

    With ``refine=(pretrain, init)``, also run ``extra_seeds`` more update seeds for that
    pair (seeds S .. S + extra_seeds - 1, Table 6.3); rerunning skips them like any cell.
    """
    # The engine and the kind import this module (the spec): import them when called.
    from studies.engine import Engine, SweepOptions
    from studies.kinds.eqlm_grid import GridKind

    engine = Engine(
        GridKind(spec, refine, extra_seeds),
        SweepOptions(tracking_uri=tracking_uri, ray_address=ray_address, root=root),
    )
    shown = None if progress is None else (lambda p: progress(p.phase, p.done, p.total))
    result: dict[str, Any] = engine.run(shown)
    return result


__all__ = [
    "EQLMSpec",
    "GridSpec",
    "PretrainSpec",
    "check_refine",
    "load_grid_spec",
    "parse_grid_spec",
    "run_grid",
    "summarise",
]
