"""The thesis's published numbers (``thesis_tables.toml``), read and validated.

Each results table becomes a :class:`ThesisTable` whose rows are one number each:
(column, metric, statistic, value, unit). The compact form of the file, one line per line
of the thesis's table, is expanded here, so that a transcription can be checked against
the thesis line by line and the code only ever sees single values.
"""

from __future__ import annotations

import functools
import tomllib
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from lander.vocabulary import TERMINAL_LABELS

DATA_FILE = Path(__file__).with_name("thesis_tables.toml")

Statistic = Literal["mean", "min", "max", "std", "count", "rate"]
STATISTICS: tuple[str, ...] = ("mean", "min", "max", "std", "count", "rate")
"""Every statistic a row may carry, in the order a table prints them."""

#: Row label and unit of every metric a thesis table or its text reports.
METRICS: dict[str, tuple[str, str]] = {
    **TERMINAL_LABELS,
    "z_position_m": ("z-position", "m"),
    "position_error_m": ("position error", "m"),
    "velocity_error_mps": ("velocity error", "m/s"),
    "update_duration_ms": ("update duration", "ms"),
    "optimiser_fuel_kg": ("optimiser fuel", "kg"),
    "trajectories": ("optimal trajectories solved", ""),
    "near_glideslope_limit": ("optimal trajectories within 2 deg of the glideslope limit", ""),
    "below_glideslope_limit": ("discretised trajectories below the glideslope limit", ""),
    "pinpoint_soft_landings": ("discretised trajectories landing within 5 m under 2 m/s", ""),
    "not_landed": ("test episodes that never reach the ground", ""),
    "landed": ("test episodes that reach the ground", ""),
    "speed_under_limit": ("episodes landing under 2 m/s", "%"),
    "position_under_limit": ("episodes landing within 5 m", "%"),
    "glideslope_satisfied": ("episodes keeping the glideslope", "%"),
}


class ThesisDataError(ValueError):
    """The data file does not match the schema; the message names the entry and field."""


def metric_label(metric: str) -> str:
    """``"xy-position (m)"``: the metric's row label with its unit, if it has one."""
    label, unit = METRICS[metric]
    return f"{label} ({unit})" if unit else label


class ThesisRow(BaseModel):
    """One number of the thesis."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    column: str = ""
    """The agent or configuration as the thesis heads it; "" in a one-column table."""
    metric: str
    statistic: Statistic
    value: float
    unit: str
    where: str | None = None
    """The section whose prose states it (rows from the text only)."""

    @model_validator(mode="after")
    def _known_metric_and_unit(self) -> ThesisRow:
        if self.metric not in METRICS:
            raise ValueError(f"metric {self.metric!r} is unknown; allowed: {sorted(METRICS)}")
        unit = METRICS[self.metric][1]
        if self.unit != unit:
            raise ValueError(f"unit {self.unit!r} of metric {self.metric!r}; allowed: {unit!r}")
        return self


def _expand(raw: Any, statistics: list[str]) -> dict[str, Any]:
    """``[column, metric, unit, v1, v2, ...]`` -> the fields of one row per statistic."""
    if not (isinstance(raw, list) and len(raw) == 3 + len(statistics)):
        raise ValueError(
            f"row {raw!r}: expected [column, metric, unit] and {len(statistics)} values "
            f"({', '.join(statistics)})"
        )
    return {"column": raw[0], "metric": raw[1], "unit": raw[2], "values": raw[3:]}


class ThesisTable(BaseModel):
    """A results table of the thesis, one :class:`ThesisRow` per number."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(pattern=r"^(\d|A)\.\d+$")
    section: str = Field(pattern=r"^(\d|A)(\.\d+)+$")
    caption: str = Field(min_length=10)
    test_episodes: int | dict[str, int] | None = None
    """Per agent: one count for every column, one per column, or None (no test episodes)."""
    statistics: tuple[Statistic, ...]
    rows: tuple[ThesisRow, ...]
    text: tuple[ThesisRow, ...] = ()

    @model_validator(mode="before")
    @classmethod
    def _expand_rows(cls, data: Any) -> Any:
        if not isinstance(data, dict) or not isinstance(data.get("statistics"), list):
            return data
        statistics = data["statistics"]
        rows = []
        for raw in data.get("rows", []):
            line = _expand(raw, statistics)
            values = line.pop("values")
            pairs = zip(statistics, values, strict=True)
            rows += [{**line, "statistic": s, "value": v} for s, v in pairs]
        return {**data, "rows": rows}

    @field_validator("statistics")
    @classmethod
    def _distinct(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if not value or len(set(value)) != len(value):
            raise ValueError(f"statistics {list(value)}: distinct, at least one; of {STATISTICS}")
        return value

    @model_validator(mode="after")
    def _consistent(self) -> ThesisTable:
        keys = [(r.column, r.metric, r.statistic) for r in (*self.rows, *self.text)]
        twice = sorted({k for k in keys if keys.count(k) > 1})
        if twice:
            raise ValueError(f"table {self.id}: (column, metric, statistic) given twice: {twice}")
        if isinstance(self.test_episodes, dict) and set(self.test_episodes) != set(self.columns):
            raise ValueError(
                f"table {self.id}: test_episodes names {sorted(self.test_episodes)}; "
                f"allowed: its columns {list(self.columns)}"
            )
        counts = (
            self.test_episodes.values()
            if isinstance(self.test_episodes, dict)
            else [self.test_episodes or 1]
        )
        if min(counts) < 1:
            raise ValueError(f"table {self.id}: test_episodes must be >= 1")
        return self

    @property
    def columns(self) -> tuple[str, ...]:
        """The table's columns (agents), in the thesis's order."""
        return tuple(dict.fromkeys(r.column for r in self.rows))

    @property
    def metrics(self) -> tuple[str, ...]:
        """The table's metrics, in the thesis's order."""
        return tuple(dict.fromkeys(r.metric for r in self.rows))

    def value(self, column: str, metric: str, statistic: str) -> float:
        """One number of the table (or of its text); KeyError if the thesis has none."""
        for r in (*self.rows, *self.text):
            if (r.column, r.metric, r.statistic) == (column, metric, statistic):
                return r.value
        raise KeyError(f"table {self.id} has no {statistic} of {metric!r} for {column!r}")

    def episodes_of(self, column: str) -> int | None:
        """The thesis's test episodes behind ``column`` (None: the table has none)."""
        if isinstance(self.test_episodes, dict):
            return self.test_episodes[column]
        return self.test_episodes


class HyperparameterSet(BaseModel):
    """One column of Table 4.3 or 4.6: the DQN hyperparameters a search chose."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    label: str
    hidden: tuple[int, ...]
    lr: float
    target_sync_steps: int
    eps_start: float
    eps_decay_episodes: int
    gamma: float
    batch_size: int
    tmax_xy_n: float
    """The lateral thrust chosen for the set in §4.3.2."""


class HyperparameterTable(BaseModel):
    """Table 4.3 or 4.6: the hyperparameters per loss, keyed by the preset that holds them."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str = Field(pattern=r"^\d\.\d+$")
    section: str
    caption: str = Field(min_length=10)
    state: Literal["shaped", "raw"]
    sets: dict[str, HyperparameterSet]


class ThesisFigure(BaseModel):
    """A figure without numbers, kept as the statement it makes."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: str
    section: str
    caption: str = Field(min_length=10)
    statement: str = Field(min_length=40)


class ThesisData(BaseModel):
    """Everything in ``thesis_tables.toml``."""

    model_config = ConfigDict(frozen=True, extra="forbid", populate_by_name=True)

    thesis_machine: str
    tables: tuple[ThesisTable, ...] = Field(alias="table")
    hyperparameters: tuple[HyperparameterTable, ...] = ()
    figures: tuple[ThesisFigure, ...] = Field(default=(), alias="figure")

    @model_validator(mode="after")
    def _unique_ids(self) -> ThesisData:
        ids = [t.id for t in self.tables] + [h.id for h in self.hyperparameters]
        twice = sorted({i for i in ids if ids.count(i) > 1})
        if twice:
            raise ValueError(f"table ids given twice: {twice}")
        return self

    def table(self, table_id: str) -> ThesisTable:
        """The results table ``table_id``; KeyError naming the known ids."""
        for t in self.tables:
            if t.id == table_id:
                return t
        raise KeyError(f"no thesis table {table_id!r}; known: {[t.id for t in self.tables]}")

    def figure(self, figure_id: str) -> ThesisFigure:
        for f in self.figures:
            if f.id == figure_id:
                return f
        raise KeyError(f"no thesis figure {figure_id!r}; known: {[f.id for f in self.figures]}")

    def hyperparameter_table(self, table_id: str) -> HyperparameterTable:
        for h in self.hyperparameters:
            if h.id == table_id:
                return h
        known = [h.id for h in self.hyperparameters]
        raise KeyError(f"no hyperparameter table {table_id!r}; known: {known}")


def parse_thesis_data(text: str, source: str = DATA_FILE.name) -> ThesisData:
    """Validate the TOML ``text``; a mismatch is one :class:`ThesisDataError` line."""
    try:
        return ThesisData.model_validate(tomllib.loads(text))
    except tomllib.TOMLDecodeError as exc:
        raise ThesisDataError(f"{source}: {exc}") from None
    except ValidationError as exc:
        first = exc.errors()[0]
        where = ".".join(str(p) for p in first["loc"])
        raise ThesisDataError(f"{source}: {where}: {first['msg']}") from None


@functools.cache
def thesis_data() -> ThesisData:
    """The project's transcription of the thesis (read once)."""
    return parse_thesis_data(DATA_FILE.read_text())


__all__ = [
    "DATA_FILE",
    "METRICS",
    "STATISTICS",
    "HyperparameterSet",
    "HyperparameterTable",
    "Statistic",
    "ThesisData",
    "ThesisDataError",
    "ThesisFigure",
    "ThesisRow",
    "ThesisTable",
    "metric_label",
    "parse_thesis_data",
    "thesis_data",
]
