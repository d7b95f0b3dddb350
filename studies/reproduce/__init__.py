"""The thesis's results regenerated beside its numbers (``lander reproduce``).

- :mod:`~studies.reproduce.thesis`: the thesis's numbers, held as data and validated.
- :mod:`~studies.reproduce.catalogue`: what each result needs at each scale.
- :mod:`~studies.reproduce.selection`: the thesis's rules for the agent a table shows.
- :mod:`~studies.reproduce.table`: our numbers beside the thesis's, as markdown.
- :mod:`~studies.reproduce.run`: one ID run end to end, with its provenance.

The names of :mod:`~studies.reproduce.run` load on first use: it imports every runner and
MLflow, and the listing, the check of an ID and a scale, the thesis's data and the
catalogue need none of them.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from studies.reproduce.catalogue import CATALOGUE, SCALES, Entry, Scale, check_request
from studies.reproduce.result import Reproduction, RunContext
from studies.reproduce.selection import RULES, Rule, best_seed
from studies.reproduce.table import Measured, Provenance, comparison_markdown, format_value
from studies.reproduce.thesis import ThesisData, ThesisTable, thesis_data

if TYPE_CHECKING:
    from studies.reproduce.run import RUNNERS, check_wired, output_name, reproduce

_FROM_RUN = frozenset({"RUNNERS", "check_wired", "output_name", "reproduce"})


def __getattr__(name: str) -> Any:
    if name in _FROM_RUN:
        return getattr(importlib.import_module("studies.reproduce.run"), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "CATALOGUE",
    "RULES",
    "RUNNERS",
    "SCALES",
    "Entry",
    "Measured",
    "Provenance",
    "Reproduction",
    "Rule",
    "RunContext",
    "Scale",
    "ThesisData",
    "ThesisTable",
    "best_seed",
    "check_request",
    "check_wired",
    "comparison_markdown",
    "format_value",
    "output_name",
    "reproduce",
    "thesis_data",
]
