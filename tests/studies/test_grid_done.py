"""A grid study whose every point has run has nothing to run (so no Ray is started)."""

from __future__ import annotations

import optuna
from optuna.distributions import CategoricalDistribution
from optuna.trial import create_trial

from studies.kinds.optuna_study import grid_done
from studies.spec import parse_spec

SPEC = {
    "name": "g",
    "kind": "grid",
    "seeds": 2,
    "episodes": 3,
    "agent": {"preset": "reward-optimised"},
    "grid": {"gamma": [0.9, 0.95]},
}


def _study_with(values: list[float]) -> optuna.Study:
    study = optuna.create_study()
    dist = {"gamma": CategoricalDistribution([0.9, 0.95])}
    for v in values:
        study.add_trial(create_trial(params={"gamma": v}, distributions=dist, value=1.0))
    return study


def test_a_grid_is_done_only_when_every_point_has_run():
    spec = parse_spec(SPEC)
    assert grid_done(_study_with([0.9]), spec) is None
    assert grid_done(_study_with([0.9, 0.9]), spec) is None  # a repeat is not a new point
    assert grid_done(_study_with([0.9, 0.95]), spec) == "all 2 points of the grid have been run"


def test_a_grid_that_allows_repeats_is_never_done_by_its_points():
    spec = parse_spec({**SPEC, "sampler": {"allow_repeats": True}})
    assert grid_done(_study_with([0.9, 0.95]), spec) is None


def test_a_killed_drivers_running_point_is_not_run_before_a_driver_starts():
    """A grid point left RUNNING by a killed driver is still to run when the next driver
    asks, before it starts, whether anything is left (the resume of a killed grid)."""
    from optuna.trial import TrialState

    spec = parse_spec(SPEC)
    study = _study_with([0.9])
    dist = {"gamma": CategoricalDistribution([0.9, 0.95])}
    running = create_trial(params={"gamma": 0.95}, distributions=dist, state=TrialState.RUNNING)
    study.add_trial(running)
    assert grid_done(study, spec) == "all 2 points of the grid have been run"  # in flight
    assert grid_done(study, spec, live_running=False) is None  # a killed driver's
