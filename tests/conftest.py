import shutil
import sqlite3
from pathlib import Path
from typing import Any

import pytest


@pytest.fixture(scope="module")
def local_ray():
    """One real local Ray per test module (loopback, no dashboard), shut down after it."""
    import ray

    ray.init(
        address="local",
        include_dashboard=False,
        num_cpus=2,
        log_to_driver=False,
        _node_ip_address="127.0.0.1",
    )
    yield
    ray.shutdown()


def _sqlite_file(db_uri: str) -> Path | None:
    """The file of a ``sqlite:///`` URI (None for any other database)."""
    prefix = "sqlite:///"
    if not db_uri.startswith(prefix) or db_uri == prefix + ":memory:":
        return None
    return Path(db_uri[len(prefix) :].split("?")[0])


@pytest.fixture(scope="session", autouse=True)
def _migrated_mlflow_stores(tmp_path_factory: pytest.TempPathFactory) -> Any:
    """A new SQLite MLflow store in this process starts as a copy of one store that MLflow
    created and migrated at the start of the session, without its default experiment.

    Creating a store runs MLflow's whole chain of schema migrations, 2-5 s each time here,
    and the suite makes dozens. The copy is MLflow's own schema, byte for byte; MLflow then
    opens it as it opens any store (its schema check, its default experiment under the
    new store's artifact root). Only files that do not exist yet are seeded, so stored
    fixtures, other databases and stores made by subprocesses (the README's commands, Ray
    workers) are created exactly as a user's are.
    """
    from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

    folder = tmp_path_factory.mktemp("mlflow-template")
    template = folder / "mlflow.db"
    SqlAlchemyStore(f"sqlite:///{template}", (folder / "artifacts").as_uri())
    with sqlite3.connect(template) as db:  # MLflow makes it again, with the new store's root
        db.execute("DELETE FROM experiment_tags WHERE experiment_id = 0")
        db.execute("DELETE FROM experiments WHERE experiment_id = 0")
    SqlAlchemyStore._engine_map.pop(f"sqlite:///{template}", None)
    original = SqlAlchemyStore.__init__

    def init(self: Any, db_uri: str, default_artifact_root: str, *args: Any, **kw: Any) -> None:
        path = _sqlite_file(db_uri)
        if path is not None and not path.exists() and path.parent.is_dir():
            shutil.copyfile(template, path)
        original(self, db_uri, default_artifact_root, *args, **kw)

    SqlAlchemyStore.__init__ = init  # type: ignore[method-assign]
    yield
    SqlAlchemyStore.__init__ = original  # type: ignore[method-assign]
