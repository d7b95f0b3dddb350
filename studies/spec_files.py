"""Spec files: the ones shipped in ``studies/specs``, and reading any TOML spec.

A spec with ``kind = "eqlm-grid"`` is a :class:`~studies.eqlm_grid.GridSpec`; every
other kind is a :class:`~studies.spec.StudySpec`.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from studies.eqlm_grid import GridSpec, parse_grid_spec
from studies.spec import StudySpec, parse_spec, read_toml


def bundled_spec(name: str) -> Path:
    """Path of a spec shipped in ``studies/specs`` (e.g. ``quickstart.toml``)."""
    return Path(str(resources.files("studies") / "specs" / name))


def read_spec(path: Path) -> StudySpec | GridSpec:
    """A TPE/grid :class:`StudySpec` or an eqlm-grid :class:`GridSpec` from a TOML file.

    Raises:
        SpecError: one line naming the file (and the field).
    """
    data = read_toml(path)
    if data.get("kind") == "eqlm-grid":
        return parse_grid_spec(data, str(path))
    return parse_spec(data, str(path))


__all__ = ["bundled_spec", "read_spec"]
