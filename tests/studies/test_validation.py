"""Held-out validation's pure parts: a trial's configuration rebuilt from what its study
stored, the held-out loss, the ranks and the table (``lander validate``, issue #16)."""

from __future__ import annotations

import dataclasses

import optuna
import pytest

from agents.search_space import suggest
from lander.vocabulary import derive_rng
from studies.errors import StudyError
from studies.losses import trial_loss
from studies.spec import parse_spec
from studies.validation import (
    ValidationRow,
    ValidationTable,
    heldout_loss,
    rank_heldout,
    rebuild_spec,
    seeds_text,
    table_markdown,
    trial_params,
    validation_key,
)

SPEC = {
    "name": "v-unit",
    "kind": "tpe",
    "seeds": [3, 5, 9],
    "episodes": 4,
    "test_episodes": 2,
    "test_env": {"tmax_xy_n": 3000.0},
    "loss": "reward_last_n",
    "loss_last_n": 2,
    "n_trials": 5,
    "agent": {"preset": "reward-optimised", "overrides": {"hidden": [8, 8]}},
    "env": {"scenario": "nominal", "overrides": {"tz_max_n": 12000.0}},
    "search_space": {
        "one_minus_gamma": {
            "type": "float",
            "low": 0.01,
            "high": 0.1,
            "log": True,
            "param": "gamma",
            "transform": "one_minus",
        },
        "eps_decay_episodes": {"type": "int", "low": 50, "high": 90},
        "target_sync_steps": {
            "type": "int",
            "low": 60,
            "high": 80,
            "at_most": "eps_decay_episodes",
        },
        "hidden_1": {"type": "categorical", "choices": [8, 16]},
    },
    "bootstrap": {"method": "percentile", "n_resamples": 300, "confidence": 0.9},
}


def test_a_trials_parameters_are_rebuilt_as_its_study_asked_them():
    spec = parse_spec(SPEC)
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=4))
    capped = 0
    for _ in range(12):
        trial = study.ask()
        asked = suggest(trial, spec.search_space_in_effect())
        study.tell(trial, 0.0)
        stored = study.trials[-1].params  # what the storage keeps: the suggestions
        assert stored["one_minus_gamma"] == pytest.approx(1 - asked["gamma"])
        capped += asked["target_sync_steps"] < stored["target_sync_steps"]
        assert trial_params(spec, stored) == asked
        assert spec.configs(trial_params(spec, stored)) == spec.configs(asked)
    assert capped > 0  # the cap was exercised


def test_a_spec_rebuilt_from_its_fingerprint_is_the_spec():
    spec = parse_spec(SPEC)
    rebuilt = rebuild_spec("v-unit", spec.fingerprint(), 7)
    assert rebuilt.fingerprint() == spec.fingerprint()
    params = {"gamma": 0.93, "eps_decay_episodes": 60, "target_sync_steps": 60, "hidden_1": 16}
    assert rebuilt.configs(params) == spec.configs(params)
    assert rebuilt.seed_list == [3, 5, 9]
    assert (rebuilt.loss, rebuilt.loss_last_n, rebuilt.test_env) == (
        "reward_last_n",
        2,
        SPEC["test_env"],
    )
    assert rebuilt.bootstrap == spec.bootstrap


def test_a_fingerprint_without_the_settings_asks_for_the_spec():
    fingerprint = parse_spec(SPEC).fingerprint()
    del fingerprint["agent"]
    with pytest.raises(StudyError, match=r"did not store its settings \(agent\).*--spec FILE"):
        rebuild_spec("v-unit", fingerprint, 1)


def test_heldout_loss_is_the_study_loss_over_the_heldout_seeds():
    spec = parse_spec(SPEC)
    losses = {12: -4.0, 10: -1.0, 11: -2.5, 15: -0.7, 13: -3.1, 14: -6.2}
    got = heldout_loss(spec, 7, losses)
    expected = trial_loss(
        [losses[s] for s in range(10, 16)],
        derive_rng("validation-bootstrap", 7, 10, 11, 12, 13, 14, 15),
        method="percentile",
        n_resamples=300,
        confidence=0.9,
    )
    assert got == expected
    assert got.value == got.ci_high and got.ci_low < got.mean < got.ci_high
    assert heldout_loss(spec, 7, dict(sorted(losses.items()))) == got  # order does not matter


def _row(rank: int, trial: int, held: float | None, note: str = "") -> ValidationRow:
    ci = None if held is None else (held - 1.0, held)
    return ValidationRow(
        rank, trial, 10.0 * rank, (9.0 * rank, 10.0 * rank), held, held, ci, None, note
    )


def test_heldout_ranks_go_by_heldout_loss_then_tuning_rank():
    rows = [_row(1, 4, 3.0), _row(2, 0, 1.0), _row(3, 9, None, "diverged"), _row(4, 2, 1.0)]
    assert [r.heldout_rank for r in rank_heldout(rows)] == [3, 1, None, 2]


def test_the_table_round_trips_and_says_why_a_row_has_no_heldout_loss():
    rows = rank_heldout([_row(1, 4, 3.25), _row(2, 0, None, "diverged: seed 11 at episode 2")])
    table = ValidationTable(
        "v-unit",
        validation_key([10, 11], 4, 0),
        (10, 11),
        (0, 1, 2),
        4,
        0,
        "area",
        "BCa",
        0.95,
        rows,
    )
    assert ValidationTable.from_json(table.to_json()) == table
    assert ValidationTable.from_json(table.to_json(), "r1") == dataclasses.replace(
        table, run_id="r1"
    )
    lines = table_markdown(table).splitlines()
    body = [ln for ln in lines if ln.startswith("| ")][1:]
    assert body == [
        "| 1 | 4 | 10 | [9, 10] | 3.25 | [2.25, 3.25] | 1 |",
        "| 2 | 0 | 20 | [18, 20] | diverged: seed 11 at episode 2 | - | - |",
    ]
    assert (
        "its 2 best trials trained again on seeds 10-11 (4 episodes each; tuned on seeds 0-2)"
        in lines[0]
    )


def test_seed_sets_and_keys():
    assert seeds_text([12, 10, 11]) == "10-12"
    assert seeds_text([1, 4, 7]) == "1, 4, 7"
    assert seeds_text([5]) == "5"
    assert validation_key([100, 101], 3000, 100) == "seeds=100-101;episodes=3000;test_episodes=100"
    assert validation_key([1, 4], 3, 0) == "seeds=1,4;episodes=3;test_episodes=0"
