"""The report page escapes what the stores hold: an experiment name or a tag value is
shown as text, never run as HTML."""

import html

from mlflow.tracking import MlflowClient

from dashboards.report import build_report

NAME = "esc<script>alert(1)</script>"
TRIAL = "<b>t</b>"


def test_names_and_tags_from_the_store_are_escaped(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    client = MlflowClient(uri)
    exp = client.create_experiment(NAME, artifact_location=(tmp_path / "a").as_uri())
    parent = client.create_run(
        exp, tags={"lander.kind": "trial", "lander.trial": TRIAL, "lander.state": "COMPLETE"}
    ).info.run_id
    client.log_metric(parent, "loss", 1.0)
    client.set_terminated(parent, "FINISHED")
    for seed in range(2):
        tags = {
            "lander.kind": "seed",
            "lander.trial": TRIAL,
            "lander.seed": str(seed),
            "mlflow.parentRunId": parent,
        }
        rid = client.create_run(exp, tags=tags).info.run_id
        for key in ("xy_position_m", "xy_velocity_mps", "z_velocity_mps", "fuel_kg"):
            for stat in ("mean", "max"):
                client.log_metric(rid, f"test_{stat}_{key}", float(seed + 1))
        client.set_terminated(rid, "FINISHED")
    page = build_report(NAME, uri, tmp_path / "report").read_text()
    assert 'id="pareto_table"' in page and 'id="test_tables"' in page
    assert "<script>" not in page and TRIAL not in page
    assert f"<h1>Experiment {html.escape(NAME)}</h1>" in page
    # Seed 0 dominates: the front's one row holds the tag as text in its Trial column,
    # and the test table links the trial by its label, escaped too.
    assert page.count(f"<td>{html.escape(TRIAL)}</td>") == 1
    assert f">trial {html.escape(TRIAL)}</a>" in page
