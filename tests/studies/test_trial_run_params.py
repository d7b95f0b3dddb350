"""A trial's parent run logs its parameters whole up to MLflow's own limit, in one call."""

from __future__ import annotations

from mlflow.tracking import MlflowClient

from studies.kinds.trial_runs import open_trial_run
from studies.spec import parse_spec

SPEC = {
    "name": "long-params",
    "kind": "tpe",
    "seeds": 2,
    "episodes": 3,
    "n_trials": 1,
    "agent": {"preset": "untuned"},
    "search_space": {"lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}},
}


def test_a_long_parameter_is_kept_to_6000_characters_and_many_fit(tmp_path) -> None:
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    eid = client.create_experiment("long-params")
    spec = parse_spec(SPEC)
    # 150 parameters (more than MLflow's 100 a request) and one of 7000 characters.
    params = {f"p{i}": i for i in range(150)}
    agent = {"hidden": "x" * 7000}
    run_id, logged = open_trial_run(client, eid, spec, 0, "sqlite", params, agent)
    stored = client.get_run(run_id).data.params
    assert stored == logged and len(stored) == 150 + 5
    assert stored["agent.hidden"] == "x" * 6000  # runs written before cut at 500
    assert stored["param.p149"] == "149"
