"""The rows of one trained column: the chosen seed, then all seeds pooled when there are
several (a column of one seed, as the thesis's raw-state agents, has no pooled row)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from studies.reproduce.selection import RULES
from studies.reproduce.training import Trained, column_rows


def _trained(seeds: int) -> Trained:
    returns = {s: np.linspace(-100.0, -10.0 * (s + 1), 600) for s in range(seeds)}
    tests = {s: pd.DataFrame({"fuel_kg": [300.0 + s, 310.0 + s, 320.0 + s]}) for s in range(seeds)}
    return Trained(returns, tests)


def test_a_column_of_several_seeds_shows_the_chosen_seed_and_the_pool() -> None:
    best, rows = column_rows("c", RULES["last-100"], _trained(3), ["fuel_kg"])
    assert best == 0  # the highest mean of the last 100 returns: -10 at the end
    assert [r.label for r in rows] == ["ours: seed 0", "ours: 3 seeds pooled"]
    assert rows[1].values["mean"] == 311.0  # nine episodes: 300..322 in threes
    assert rows[1].ci is not None


def test_a_column_of_one_seed_shows_that_seed_once() -> None:
    best, rows = column_rows("c", RULES["last-100"], _trained(1), ["fuel_kg"])
    assert best == 0
    assert [r.label for r in rows] == ["ours: seed 0"]
    assert rows[0].values["mean"] == 310.0
