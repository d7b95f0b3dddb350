"""DQN and PPO agents trained over seeds through the study engine (Tables 4.4, 4.5, 4.7,
5.4, A.3) and the searches behind Tables 4.3 and 4.6.
"""

from __future__ import annotations

from studies.reproduce.result import Runner

RUNNERS: dict[str, Runner] = {}
"""The IDs this module runs."""


__all__ = ["RUNNERS"]
