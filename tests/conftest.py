"""The suite's shared fixtures. Importing :mod:`lander` first puts the test processes, and
every process they start, at the arithmetic level ``lander`` computes at
(:mod:`lander.numerics`: portable unless ``LANDER_NUMERICS=native``), before any test
module loads numpy: the regression fixtures hold that level's numbers.
"""

import lander  # noqa: F401, I001  (first, before anything loads numpy)
import os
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
    """New SQLite MLflow stores start from the product's template, kept for the session.

    ``studies.stores.open_tracking`` starts each new SQLite store as a copy of a migrated
    empty one (:func:`studies.stores.tracking_template`), which it keeps in the user's
    cache folder. The suite points that folder at a session folder, for itself and for the
    processes it starts (the README's commands, Ray workers), and makes stores that a test
    creates in this process directly with MLflow start from the same template: creating a
    store otherwise runs MLflow's whole chain of schema migrations, 2-5 s each time here.
    """
    from mlflow.store.tracking.sqlalchemy_store import SqlAlchemyStore

    from studies.stores import seed_tracking_store, tracking_template

    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("cache"))
    cache = tracking_template().parent
    original = SqlAlchemyStore.__init__

    def init(self: Any, db_uri: str, default_artifact_root: str, *args: Any, **kw: Any) -> None:
        path = _sqlite_file(db_uri)
        if path is not None and cache not in path.parents:  # not the template being built
            seed_tracking_store(path)
        original(self, db_uri, default_artifact_root, *args, **kw)

    SqlAlchemyStore.__init__ = init  # type: ignore[method-assign]
    yield
    SqlAlchemyStore.__init__ = original  # type: ignore[method-assign]


@pytest.fixture(autouse=True)
def _no_tracking_uri_left_behind() -> Any:
    """A test that calls ``mlflow.set_tracking_uri`` sets ``MLFLOW_TRACKING_URI`` in this
    process's environment, which ``lander`` honours (and the commands a later test starts
    inherit): put it back as it was after every test."""
    before = os.environ.get("MLFLOW_TRACKING_URI")
    yield
    if os.environ.get("MLFLOW_TRACKING_URI") != before:
        import sys

        mlflow = sys.modules.get("mlflow")
        if mlflow is not None:
            mlflow.set_tracking_uri(before)  # None unsets the variable and MLflow's global
        if before is None:
            os.environ.pop("MLFLOW_TRACKING_URI", None)
        else:
            os.environ["MLFLOW_TRACKING_URI"] = before
