"""Table 6.9 (the time of one EQLM update, this host beside the thesis's) and Figure
6.10 (output-weight change, EQLM against RMSprop, compared in words).
"""

from __future__ import annotations

from studies.reproduce.result import Runner

RUNNERS: dict[str, Runner] = {}
"""The IDs this module runs."""


__all__ = ["RUNNERS"]
