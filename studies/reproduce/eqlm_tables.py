"""The chapter-6 tables of EQLM agents: the Pareto fronts of the grid (Tables 6.2, 6.3),
the chosen agent's tests (6.4, 6.5) and the changed environment (6.7, 6.8).
"""

from __future__ import annotations

from studies.reproduce.result import Runner

RUNNERS: dict[str, Runner] = {}
"""The IDs this module runs."""


__all__ = ["RUNNERS"]
