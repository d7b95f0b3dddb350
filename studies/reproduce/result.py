"""What a reproduction runner hands back: our rows and how they were made."""

from __future__ import annotations

from dataclasses import dataclass

from studies.reproduce.table import Measured


@dataclass(frozen=True)
class Reproduction:
    """Our side of one thesis table, before its provenance is added."""

    table_id: str
    measured: tuple[Measured, ...]
    seeds: str
    """The seeds behind the rows, in words (``0-7``, or why there are none)."""
    budget: str
    """What ran, e.g. ``33 of the 33 initial conditions``."""
    notes: tuple[str, ...] = ()
    """How the rows were made, one line each (printed under the table)."""


__all__ = ["Reproduction"]
