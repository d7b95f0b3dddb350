"""A new SQLite tracking store starts as a copy of a migrated empty one, kept per MLflow
version in the user's cache folder, instead of running MLflow's schema migrations again.

Each check runs in a fresh interpreter: the suite's own conftest seeds stores made in its
process, and would hide what the product does.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

MIGRATING = "Creating initial MLflow database tables"
"""What MLflow logs when it builds a store's schema."""

PROBE = """
import json, sys
from studies.stores import open_tracking, tracking_template
client = open_tracking(sys.argv[1])
run = client.create_run(client.create_experiment("e"))
client.log_metric(run.info.run_id, "m", 2.5)
print(json.dumps({
    "template": str(tracking_template()),
    "default_root": client.get_experiment("0").artifact_location,
    "metric": client.get_run(run.info.run_id).data.metrics["m"],
    "experiments": sorted(e.name for e in client.search_experiments()),
}))
"""


REPO = Path(__file__).resolve().parents[2]


def _new_store(db: Path, cache: Path | str, **extra: str) -> tuple[dict, str]:
    """Open a new store at ``db`` in a fresh interpreter that runs in ``db``'s folder."""
    env = {
        **os.environ,
        **extra,
        "XDG_CACHE_HOME": str(cache),
        "PYTHONPATH": str(REPO),
        "MLFLOW_LOGGING_LEVEL": "INFO",  # `lander` in this process sets WARNING for its runs
    }
    done = subprocess.run(
        [sys.executable, "-c", PROBE, f"sqlite:///{db}"],
        capture_output=True,
        text=True,
        env=env,
        cwd=db.parent,
        timeout=300,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1]), done.stderr


def test_the_second_new_store_is_a_copy_and_opens_as_any_store(tmp_path: Path):
    cache = tmp_path / "cache"
    first, said = _new_store(tmp_path / "a.db", cache)
    template = Path(first["template"])
    assert template.parent == cache / "lander" and template.is_file()
    assert MIGRATING in said  # the first one built the template
    second, said = _new_store(tmp_path / "b.db", cache)
    assert MIGRATING not in said
    assert second["metric"] == 2.5
    assert second["experiments"] == ["Default", "e"]
    # MLflow made the default experiment anew, under this store's root, not the template's
    assert second["default_root"].endswith(str(tmp_path / "mlruns" / "0"))
    assert not list(tmp_path.glob(".*.part"))


def test_without_a_writable_cache_mlflow_builds_the_store_itself(tmp_path: Path):
    blocked = tmp_path / "not-a-folder"
    blocked.write_text("")
    for name in ("a.db", "b.db"):
        found, said = _new_store(tmp_path / name, blocked)
        assert MIGRATING in said
        assert found["metric"] == 2.5 and found["experiments"] == ["Default", "e"]


def test_a_damaged_template_is_built_again(tmp_path: Path):
    cache = tmp_path / "cache"
    first, _ = _new_store(tmp_path / "a.db", cache)
    template = Path(first["template"])
    template.write_bytes(b"not a database at all")
    found, said = _new_store(tmp_path / "b.db", cache)
    assert MIGRATING in said  # built again, then copied
    assert found["metric"] == 2.5 and found["experiments"] == ["Default", "e"]
    _, said = _new_store(tmp_path / "c.db", cache)
    assert MIGRATING not in said  # the new template serves the next store


def test_a_relative_cache_folder_is_ignored_as_the_xdg_rules_say(tmp_path: Path):
    home = tmp_path / "home"
    home.mkdir()
    found, _ = _new_store(tmp_path / "a.db", "relative-cache", HOME=str(home))
    assert Path(found["template"]) == home / ".cache" / "lander" / Path(found["template"]).name
    assert Path(found["template"]).is_file()
    assert not (tmp_path / "relative-cache").exists()
    assert found["metric"] == 2.5
