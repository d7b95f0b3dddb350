"""The chained EQLM grid end to end (reduced 2 x 2 x 2) through Ray and MLflow."""

import html

import mlflow
import pytest
from mlflow.tracking import MlflowClient

from cli.main import main
from studies.eqlm_grid import load_grid_spec, parse_grid_spec, run_grid
from studies.spec import SpecError
from studies.spec_files import bundled_spec


@pytest.fixture(scope="module", autouse=True)
def _ray(local_ray):
    yield


def test_reduced_grid_records_every_run_and_resumes_without_duplicates(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    calls: list[tuple[str, int, int]] = []
    result = run_grid(spec, uri, tmp_path, progress=lambda *a: calls.append(a))
    assert result["cells_finished"] == 8 and result["pretrain_runs"] == 2
    # Progress: pretraining episodes (2 runs x 3 episodes) first, then the 8 cells.
    phases = [c[0] for c in calls]
    assert phases == sorted(phases, key=["pretrain", "cells"].index)
    assert calls[0] == ("pretrain", 0, 6) and ("pretrain", 6, 6) in calls
    assert calls[-1] == ("cells", 8, 8)
    client = MlflowClient(uri)
    eid = result["experiment_id"]
    mlflow.set_tracking_uri(uri)
    grid = mlflow.search_runs(experiment_ids=[eid], filter_string="tags.`lander.kind` = 'cell'")
    assert len(grid) == 8  # one search gives the whole grid as a DataFrame
    assert {
        "metrics.test_mean_xy_position_m",
        "metrics.test_max_fuel_kg",
        "metrics.test_success_rate",
        "metrics.test_glideslope_rate",
    } <= set(grid.columns)
    cells = {
        (r["tags.lander.pretrain"], r["tags.lander.init"], r["tags.lander.seed"])
        for _, r in grid.iterrows()
    }
    assert len(cells) == 8
    inits = client.search_runs([eid], "tags.`lander.kind` = 'init'")
    pretrains = client.search_runs([eid], "tags.`lander.kind` = 'pretrain'")
    assert len(inits) == 4 and len(pretrains) == 2
    init_ids = {r.info.run_id for r in inits}
    assert set(grid["tags.mlflow.parentRunId"]) <= init_ids
    assert {r.data.tags["mlflow.parentRunId"] for r in inits} == {r.info.run_id for r in pretrains}
    assert all(
        "pretrained.pt" in {a.path for a in client.list_artifacts(r.info.run_id)} for r in pretrains
    )
    # Interrupt: three cells lost; the rerun finishes exactly those, nothing twice.
    for run_id in grid["run_id"][:3]:
        client.delete_run(run_id)
    again = run_grid(spec, uri, tmp_path)
    assert again["cells_run"] == 3 and again["cells_finished"] == 8
    after = mlflow.search_runs(experiment_ids=[eid], filter_string="tags.`lander.kind` = 'cell'")
    keys = [
        (r["tags.lander.pretrain"], r["tags.lander.init"], r["tags.lander.seed"])
        for _, r in after.iterrows()
    ]
    assert len(keys) == len(set(keys)) == 8
    assert len(client.search_runs([eid], "tags.`lander.kind` = 'pretrain'")) == 2
    # The Pareto table of the grid, in the form of Table 6.2.
    out = tmp_path / "front.md"
    assert (
        main(["pareto", "--experiment", spec.name, "--tracking-uri", uri, "--out", str(out)]) == 0
    )
    assert "Pre. Run" in out.read_text() and "Init. Run" in out.read_text()


def test_grid_spec_errors():
    with pytest.raises(SpecError, match=r"pretrain\.preset"):
        parse_grid_spec({"name": "g", "kind": "eqlm-grid", "pretrain": {"preset": "ppo-default"}})
    with pytest.raises(SpecError, match="inits"):
        parse_grid_spec({"name": "g", "kind": "eqlm-grid", "inits": 0})


def test_refine_runs_more_seeds_for_one_pair(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    run_grid(spec, uri, tmp_path)
    refined = run_grid(spec, uri, tmp_path, refine=(1, 0), extra_seeds=3)
    assert refined["cells_run"] == 3 and refined["cells_finished"] == 11
    mlflow.set_tracking_uri(uri)
    pair = mlflow.search_runs(
        experiment_ids=[refined["experiment_id"]],
        filter_string="tags.`lander.kind` = 'cell' and tags.`lander.pretrain` = '1' "
        "and tags.`lander.init` = '0'",
    )
    assert sorted(pair["tags.lander.seed"].astype(int)) == [0, 1, 2, 3, 4]
    assert run_grid(spec, uri, tmp_path, refine=(1, 0), extra_seeds=3)["cells_run"] == 0
    from studies.errors import StudyError

    with pytest.raises(StudyError, match="refine"):
        run_grid(spec, uri, tmp_path, refine=(7, 0))


def test_changed_environment_study_on_tiny_budgets(tmp_path):
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    run_grid(spec, uri, tmp_path)
    out = tmp_path / "changed"
    assert (
        main(
            [
                "changed-env",
                str(bundled_spec("eqlm-grid-reduced.toml")),
                "--pretrain",
                "0",
                "--init",
                "1",
                "--max-exponent",
                "2",
                "--seeds",
                "2",
                "--test-episodes",
                "2",
                "--terminal-descent",
                "--tracking-uri",
                uri,
                "--out",
                str(out),
            ]
        )
        == 0
    )
    import pandas as pd

    frame = pd.read_csv(out / "changed_env.csv")
    assert set(frame["mode"]) == {"offline", "online", "open_loop"}
    assert sorted(frame[frame["mode"] == "online"]["n_ep"].unique()) == [2, 4]
    assert (out / "figure_6_7.png").stat().st_size > 2000
    assert "open_loop" in (out / "table_6_7.md").read_text()


def test_report_of_a_grid(tmp_path):
    from dashboards.report import build_report

    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    run_grid(spec, uri, tmp_path)
    page = build_report(spec.name, uri, tmp_path / "report").read_text()
    assert 'id="pareto_table"' in page and 'id="test_tables"' in page
    assert "Pre. Run" in page
    # Cells record the reward-hacking counts, so the test table's last line gives them.
    client = MlflowClient(uri)
    eid = client.get_experiment_by_name(spec.name).experiment_id
    runs = client.search_runs([eid], "tags.`lander.kind` = 'cell'")
    episodes = int(sum(r.data.metrics["test_episodes"] for r in runs))
    landed = int(sum(r.data.metrics["test_landed"] for r in runs))
    assert episodes == len(runs) * spec.test_episodes
    assert f"reward hacking: {landed} of {episodes} reached r_z <= 0" in html.unescape(page)


@pytest.mark.slow  # two reduced grids: about 45 s on 2 busy cores
def test_a_cell_has_the_same_numbers_alone_as_in_a_batch(tmp_path):
    # Batches of 4 cells, and every cell alone: the same pretraining runs and cell seeds
    # (they do not depend on the experiment's name), so every cell must match exactly.
    spec = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    alone = spec.model_copy(update={"name": "one-cell-per-task", "cells_per_task": 1})
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    frames = []
    for s in (spec, alone):
        eid = run_grid(s, uri, tmp_path)["experiment_id"]
        mlflow.set_tracking_uri(uri)
        cells = mlflow.search_runs([eid], "tags.`lander.kind` = 'cell'")
        keys = ["tags.lander.pretrain", "tags.lander.init", "tags.lander.seed"]
        metrics = sorted(c for c in cells.columns if c.startswith("metrics.test_"))
        frames.append(cells.sort_values(keys)[keys + metrics].reset_index(drop=True))
    assert len(frames[0]) == 8
    assert frames[0]["metrics.test_mean_fuel_kg"].nunique() > 1  # the cells differ
    import pandas as pd

    pd.testing.assert_frame_equal(frames[0], frames[1])


def test_online_updates_draw_from_the_agents_memory_and_the_demonstrations(tmp_path):
    # §6.3.2: k_agent/demo samples come from the agent's memory and the optimal-control
    # demonstrations together; a grid stored before scheme 4 drew from the agent's alone.
    import numpy as np

    from lander.config import make_config
    from lander.demo_file import Demonstrations, metadata_for, save_demonstrations
    from lander.vector import PoweredDescentVectorEnv
    from studies.kinds.eqlm_seeds import GridSeeds
    from studies.kinds.eqlm_tasks import build_agents

    base = load_grid_spec(bundled_spec("eqlm-grid-reduced.toml"))
    env = make_config(base.pretrain.scenario, **base.pretrain.env_overrides)
    vec = PoweredDescentVectorEnv(1, config=env)
    obs, _ = vec.reset(seed=0)
    rows = []
    for a in np.random.default_rng(0).integers(vec.actions.n, size=(40, 1)):
        nxt, r, term, _, info = vec.step(a)
        rows.append((obs[0], a[0], r[0], info["final_obs"][0], term[0]))
        obs = nxt
    demos = Demonstrations(*(np.array(x) for x in zip(*rows, strict=True)), metadata_for(env))
    path = save_demonstrations(tmp_path / "demos.npz", demos, env)
    pretrain = base.pretrain.model_copy(update={"demos": str(path)})
    spec = base.model_copy(update={"name": "with-demos", "pretrain": pretrain})
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    eid = run_grid(spec, uri, tmp_path)["experiment_id"]
    client = MlflowClient(uri)
    (run, *_) = client.search_runs([eid], "tags.`lander.kind` = 'pretrain'")
    sizes = {}
    for scheme in (3, 4):
        seeds = GridSeeds(scheme)
        agents, _ = build_agents(
            spec,
            client,
            run.info.run_id,
            seeds.replay_sample(0),
            [seeds.cell(0, 0, 0)],
            None,
            scheme,
        )
        sizes[scheme] = len(agents.agent_memory)
        memory = agents.agent_memory
    replay = sizes[3]
    assert replay > 0 and sizes[4] == replay + len(demos)
    # The demonstrations follow the agent's transitions, as they were stored.
    np.testing.assert_array_equal(memory.action[replay:], demos.action)
    np.testing.assert_allclose(memory.reward[replay:], demos.reward)
