"""New experiments record the scheme; stored ones (no tag: scheme 1) keep their conventions.

A grid stored before the scheme tag derives its seeds by the old arithmetic, so that it
resumes to the same numbers; a new grid derives them through ``SeedSequence``. A TPE
study's seed runs name their network ``network_seed<k>.pt``, or ``qnetwork.pt`` in an
experiment stored before the tag.
"""

from __future__ import annotations

import pytest
from mlflow.tracking import MlflowClient

from lander.vocabulary import derive_seed
from studies.changed_env import ChangedEnvKind
from studies.engine import Engine, SweepOptions, run_sweep
from studies.eqlm_grid import load_grid_spec
from studies.kinds.eqlm_grid import GridKind
from studies.spec import parse_spec
from studies.spec_files import bundled_spec

TINY = {
    "kind": "tpe",
    "seeds": 2,
    "episodes": 3,
    "test_episodes": 0,
    "loss": "area",
    "n_trials": 1,
    "agent": {
        "preset": "untuned",
        "overrides": {"hidden": [8, 8], "batch_size": 8, "replay_capacity": 500},
    },
    "search_space": {"lr": {"type": "float", "low": 1e-4, "high": 1e-2, "log": True}},
    "bootstrap": {"n_resamples": 500},
    "parallel": {"trials_in_flight": 1, "seeds_per_task": 2},
}


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


def _grid_store(tmp_path, scheme_tag: str | None) -> tuple[str, MlflowClient, str]:
    """A grid experiment with two finished pretraining runs (tagged as a grid stores them),
    as an older version (no scheme tag) or this one wrote it."""
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    tags = {"lander.kind": "eqlm-grid"}
    if scheme_tag is not None:
        tags["lander.scheme"] = scheme_tag
    art = (tmp_path / "mlartifacts" / "eqlm-grid-reduced").resolve()
    eid = client.create_experiment("eqlm-grid-reduced", art.as_uri(), tags)
    for p in (0, 1):
        run = client.create_run(eid, tags={"lander.kind": "pretrain", "lander.pretrain": str(p)})
        client.set_terminated(run.info.run_id, "FINISHED")
    return uri, client, eid


def _cell_seeds(kind: GridKind) -> dict[tuple[int, int, int], tuple[int, ...]]:
    """(pretrain, init, seed) -> (replay, init, update, train env, test env) of every cell
    the kind hands the engine."""
    out = {}
    for unit in kind.next_units():
        _, pretrain, _, replay, cells, *_ = unit.args
        for init, seed, _, s in cells:
            out[(pretrain, init, seed)] = (replay, s.init, s.update, s.train_env, s.test_env)
    return out


def test_a_new_grid_records_the_scheme_and_derives_its_seeds(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    kind = GridKind(spec)
    Engine(kind, SweepOptions(tracking_uri=uri, root=tmp_path))
    exp = MlflowClient(uri).get_experiment_by_name(spec.name)
    assert exp.tags == {"lander.kind": "eqlm-grid", "lander.scheme": "4"}
    # Its pretraining runs are missing: the first unit trains them, streaming its episodes.
    (unit,) = kind.next_units()
    assert unit.streaming and unit.args[1] == [0, 1]


def test_a_grid_stored_without_the_tag_keeps_the_old_seed_arithmetic(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri, client, eid = _grid_store(tmp_path, None)
    kind = GridKind(spec)
    Engine(kind, SweepOptions(tracking_uri=uri, root=tmp_path))
    seeds = _cell_seeds(kind)
    assert len(seeds) == 8
    # The version before the tag: replay 10_000 + p, init p*1000 + i, update and training
    # episodes p*1_000_000 + i*1000 + s, test episodes 500_000_000 above them.
    assert seeds[(1, 0, 1)] == (10_001, 1000, 1_000_001, 1_000_001, 501_000_001)
    assert seeds[(0, 1, 0)] == (10_000, 1, 1000, 1000, 500_001_000)
    assert "lander.scheme" not in client.get_experiment(eid).tags  # stored data unchanged


def test_a_grid_of_this_scheme_derives_every_seed(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri, _, _ = _grid_store(tmp_path, "2")
    kind = GridKind(spec)
    Engine(kind, SweepOptions(tracking_uri=uri, root=tmp_path))
    seeds = _cell_seeds(kind)
    assert seeds[(1, 0, 1)] == (
        derive_seed("replay-sample", 1),
        derive_seed("eqlm-init", 1, 0),
        derive_seed("eqlm-update", 1, 0, 1),
        derive_seed("eqlm-env", 1, 0, 1),
        derive_seed("eqlm-test-env", 1, 0, 1),
    )
    assert len({v for s in seeds.values() for v in s[2:]}) == 3 * len(seeds)  # all distinct


def _changed_seeds(uri: str, tmp_path) -> dict[int, list[tuple[int, ...]]]:
    """N_ep -> (init, update, train env, test env) of each seed of the changed-env units."""
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    kind = ChangedEnvKind(spec, 1, 0, range(1, 3), 2, 2, False)
    Engine(kind, SweepOptions(tracking_uri=uri, root=tmp_path))
    return {
        unit.args[6]: [(s.init, s.update, s.train_env, s.test_env) for s in unit.args[4]]
        for unit in kind.next_units()
    }


def test_the_changed_environment_study_follows_its_grids_scheme(tmp_path):
    (tmp_path / "old").mkdir()
    old, _, _ = _grid_store(tmp_path / "old", None)
    assert _changed_seeds(old, tmp_path / "old") == {
        0: [(1000, 1_010_000, 20_000_000, 20_000_000), (1000, 1_010_001, 20_000_001, 20_000_001)],
        2: [(1000, 1_010_000, 20_000_001, 20_000_000), (1000, 1_010_001, 20_000_002, 20_000_001)],
        4: [(1000, 1_010_000, 20_000_002, 20_000_000), (1000, 1_010_001, 20_000_003, 20_000_001)],
    }
    (tmp_path / "new").mkdir()
    new, _, _ = _grid_store(tmp_path / "new", "2")
    seeds = _changed_seeds(new, tmp_path / "new")
    assert seeds[4][1] == (
        derive_seed("eqlm-init", 1, 0),
        derive_seed("changed-env-update", 1, 0, 1),
        derive_seed("changed-env-train", 1, 0, 1, 2),
        derive_seed("changed-env", 1, 0, 1),
    )


def _networks(client: MlflowClient, eid: str) -> set[str]:
    seeds = client.search_runs([eid], "tags.`lander.kind` = 'seed'")
    assert len(seeds) == 2
    return {a.path for r in seeds for a in client.list_artifacts(r.info.run_id) if ".pt" in a.path}


def test_a_study_stored_without_the_tag_keeps_qnetwork_pt_and_a_new_one_names_seeds(tmp_path):
    data = dict(TINY)
    # As the version before the tag created a study's experiment.
    client = MlflowClient(f"sqlite:///{tmp_path}/mlflow.db")
    art = (tmp_path / "mlartifacts" / "stored").resolve()
    eid = client.create_experiment("stored", art.as_uri(), {"lander.kind": "tpe"})
    run_sweep(parse_spec({**data, "name": "stored"}), SweepOptions(root=tmp_path))
    assert _networks(client, eid) == {"qnetwork.pt"}
    assert "lander.scheme" not in client.get_experiment(eid).tags
    summary = run_sweep(parse_spec({**data, "name": "new"}), SweepOptions(root=tmp_path))
    assert client.get_experiment(summary.experiment_id).tags["lander.scheme"] == "4"
    assert _networks(client, summary.experiment_id) == {"network_seed0.pt", "network_seed1.pt"}
