"""The catalogue of ``lander reproduce``: coverage, budgets, protocol, and the best-seed rule."""

from __future__ import annotations

import numpy as np
import pytest

from studies.reproduce.budget import dqn
from studies.reproduce.catalogue import CATALOGUE, SCALES
from studies.reproduce.selection import RULES, best_seed
from studies.reproduce.thesis import thesis_data


def test_every_result_of_the_thesis_data_has_an_entry_and_back() -> None:
    data = thesis_data()
    held = [t.id for t in data.tables] + [h.id for h in data.hyperparameters]
    held += [f.id for f in data.figures]
    assert sorted(CATALOGUE) == sorted(held)


@pytest.mark.parametrize("entry", CATALOGUE.values(), ids=list(CATALOGUE))
def test_each_entry_has_work_at_every_scale_and_a_rule_for_every_column(entry) -> None:
    assert all(entry.work[scale] for scale in SCALES)
    tables = {t.id: t for t in thesis_data().tables}
    if entry.id in tables and set(entry.selection) != {""}:
        assert set(entry.selection) == set(tables[entry.id].columns)
    for after in entry.after:
        assert after in CATALOGUE


@pytest.mark.parametrize("entry", CATALOGUE.values(), ids=list(CATALOGUE))
def test_the_reduced_scale_fits_in_two_hours_on_two_cores(entry) -> None:
    assert entry.minutes("reduced") <= 120
    assert entry.minutes("smoke") <= entry.minutes("reduced")


@pytest.mark.parametrize("entry", CATALOGUE.values(), ids=list(CATALOGUE))
def test_the_full_scale_tests_as_many_episodes_as_the_thesis(entry) -> None:
    tables = {t.id: t for t in thesis_data().tables}
    if entry.id in ("4.3", "4.6"):  # their agents are tested as Tables 4.4 and 4.7
        counts = {tables["4.4"].test_episodes}
    elif entry.id in tables:
        episodes = tables[entry.id].test_episodes
        counts = set(episodes.values()) if isinstance(episodes, dict) else {episodes}
    else:
        counts = {None}
    tested = [w for w in entry.work["full"] if w.count("test episodes")]
    if counts == {None}:
        assert tested == []
        return
    for work in tested:
        per_agent = work.count("test episodes")
        pooled = per_agent * max(work.count("seeds"), 1)
        # per agent, or (Table 6.7's protocol) seeds x episodes per seed
        assert per_agent in counts or pooled in counts, work.describe()


def test_the_dqn_estimate_matches_the_measured_run() -> None:
    # measured: 8 seeds x 4000 episodes of the reward-optimised set took ~85 min on one core
    assert 75 <= dqn("reward-optimised", 8, 4000, 0).core_minutes <= 95


def _curves() -> dict[int, np.ndarray]:
    early = np.r_[np.full(100, -40.0), np.full(900, -20.0)]  # learns at once, plateaus low
    late = np.r_[np.full(700, -100.0), np.full(300, -10.0)]  # learns late, ends highest
    dip = np.r_[np.full(950, -15.0), np.full(50, -60.0)]  # good, then collapses at the end
    return {0: early, 1: late, 2: dip}


def test_each_chapter_picks_its_own_best_seed() -> None:
    curves = _curves()
    # area (Eq. 4.19): mean area per interval; seed 2 (-17.2) beats 0 (-22) and 1 (-73)
    assert best_seed(curves, RULES["area"]) == 2
    # reward (Eq. 4.20): last 500 episodes: 0 -> -20, 1 -> -46, 2 -> -19.5
    assert best_seed(curves, RULES["reward"]) == 2
    # last 100 (§5.4.4): 0 -> -20, 1 -> -10, 2 -> -37.5
    assert best_seed(curves, RULES["last-100"]) == 1


def test_a_tie_goes_to_the_lowest_seed_and_a_non_loss_rule_is_refused() -> None:
    flat = np.full(10, -5.0)
    assert best_seed({3: flat, 1: flat, 2: flat}, RULES["area"]) == 1
    with pytest.raises(ValueError, match="pareto"):
        best_seed({0: flat}, RULES["pareto"])


@pytest.mark.parametrize("result_id", ["4.3", "4.6"])
@pytest.mark.parametrize(("scale", "trials", "random"), [("full", 100, 10), ("reduced", 6, 3)])
def test_a_search_samples_at_random_for_half_its_trials_at_most_ten_then_tpe(
    result_id: str, scale: str, trials: int, random: int
) -> None:
    from studies.reproduce.searches import SEARCHES, search_spec

    for search in SEARCHES[result_id][1]:
        spec = search_spec(result_id, search, scale)
        assert (spec["n_trials"], spec["sampler"]["n_startup_trials"]) == (trials, random)
