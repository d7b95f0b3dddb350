"""What the engine opens for a study kind: its stores, and its MLflow experiment.

The experiment is created here and nowhere else, with the one artifact rule: when the
tracking URI is a server (``http://``, ``https://``), artifacts go through the server
(``artifact_location=None``, the server's own artifact root), because a Ray worker in
another container cannot write into this machine's folders; a local store keeps them in
``ROOT/mlartifacts/<name>``. A new experiment records the vocabulary's :data:`SCHEME` in
its :data:`SCHEME_TAG`; one stored without the tag is scheme 1, and its kind keeps that
scheme's conventions (seeds, file names) so that it resumes to the same numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from lander.vocabulary import SCHEME, SCHEME_TAG, TAG_KIND, stored_scheme


@dataclass(frozen=True)
class Experiment:
    """An MLflow experiment and the scheme its runs are written with."""

    id: str
    scheme: int


def artifact_folder(tracking_uri: str, root: Path, name: str) -> Path | None:
    """Where a new experiment's artifacts go: None (through the server) for an http(s)
    tracking URI, else the folder ``ROOT/mlartifacts/<name>``."""
    if urlsplit(tracking_uri).scheme in ("http", "https"):
        return None
    return (root / "mlartifacts" / name).resolve()


@dataclass
class Context:
    """The stores the engine opened for one kind (see the module docstring)."""

    name: str
    """The experiment's name (the study's name)."""
    tag: str
    """The experiment's ``lander.kind`` tag."""
    root: Path
    tracking_uri: str
    client: Any
    """An ``MlflowClient`` on :attr:`tracking_uri`."""
    storage_url: str | None = None
    storage: Any = None
    """The Optuna storage, for a kind that keeps one."""
    ray_address: str | None = None

    def existing_experiment(self) -> Experiment | None:
        """The stored experiment, or None when there is none (nothing is created)."""
        found = self.client.get_experiment_by_name(self.name)
        if found is None:
            return None
        return Experiment(str(found.experiment_id), stored_scheme(found.tags))

    def experiment(self) -> Experiment:
        """The experiment, created (with the artifact rule and the scheme tag) if new."""
        found = self.existing_experiment()
        if found is not None:
            return found
        folder = artifact_folder(self.tracking_uri, self.root, self.name)
        if folder is not None:
            folder.mkdir(parents=True, exist_ok=True)
        eid = self.client.create_experiment(
            self.name,
            artifact_location=None if folder is None else folder.as_uri(),
            tags={TAG_KIND: self.tag, SCHEME_TAG: str(SCHEME)},
        )
        return Experiment(str(eid), SCHEME)


__all__ = ["Context", "Experiment", "artifact_folder"]
