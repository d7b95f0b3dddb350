"""A scale that cuts the thesis's training episodes keeps epsilon's schedule in shape: the
agents end exploring at the same fraction of their run as the thesis's (Eq. 2.11), so the
greedy policies a table tests are the ones trained. Read from the specs each scale runs."""

from __future__ import annotations

from typing import Any

import pytest

from agents.config import PRESETS
from studies.eqlm_grid import parse_grid_spec
from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.searches import SEARCHES, search_spec
from studies.reproduce.training import SETUPS, study_spec
from studies.spec import read_toml
from studies.spec_files import bundled_spec


def _greedy_from(spec: dict[str, Any]) -> float:
    """The fraction of a DQN spec's run after which epsilon has reached its floor."""
    config = PRESETS[spec["agent"]["preset"]].model_copy(
        update=dict(spec["agent"].get("overrides", {}))
    )
    episode = next(e for e in range(spec["episodes"] + 2) if config.epsilon(e) == 0.0)
    return episode / spec["episodes"]


CUT = [
    (s, scale)
    for s in SETUPS
    if s.preset in PRESETS and s.key != "preset"
    for scale in ("reduced", "smoke")
]


@pytest.mark.parametrize(("setup", "scale"), CUT, ids=[f"{s.result_id}-{c}" for s, c in CUT])
def test_a_cut_training_table_ends_exploring_where_the_thesiss_does(setup, scale) -> None:
    full, cut = study_spec(setup, "full", None), study_spec(setup, scale, None)
    assert cut["episodes"] < full["episodes"]
    # within one episode of the cut run (rounding N_eps to whole episodes)
    assert _greedy_from(cut) == pytest.approx(_greedy_from(full), abs=1.0 / cut["episodes"])


def test_a_reduced_search_searches_schedules_of_the_thesiss_shapes() -> None:
    for result_id, (_, searches) in SEARCHES.items():
        full_episodes = CATALOGUE[result_id].work["full"][0].count("episodes")
        for search in searches:
            full = search_spec(result_id, search, "full")["search_space"]["eps_decay_episodes"]
            cut_spec = search_spec(result_id, search, "reduced")
            cut = cut_spec["search_space"]["eps_decay_episodes"]
            episodes = cut_spec["episodes"]
            for end in ("low", "high"):
                thesis_fraction = full[end] / full_episodes
                assert cut[end] / episodes == pytest.approx(
                    thesis_fraction, abs=cut["step"] / episodes
                ), (result_id, search.key, end)


@pytest.mark.parametrize("scale", ["reduced", "smoke"])
def test_chapter_6s_cut_pretraining_keeps_table_6_1s_schedule(scale) -> None:
    thesis = parse_grid_spec(read_toml(bundled_spec("eqlm-grid.toml")))
    ours = parse_grid_spec(read_toml(bundled_spec(f"reproduce-6-{scale}.toml")))
    preset = PRESETS[thesis.pretrain.preset]

    def fraction(spec: Any) -> float:
        n_eps = spec.pretrain.overrides.get("eps_decay_episodes", preset.eps_decay_episodes)
        return float(n_eps) / spec.pretrain.episodes

    assert ours.pretrain.episodes < thesis.pretrain.episodes
    assert fraction(ours) == pytest.approx(fraction(thesis), abs=1.0 / ours.pretrain.episodes)
