"""Where a reproduced table came from: the commit, the machine and the arithmetic."""

from __future__ import annotations

import os
import platform
from collections import Counter
from pathlib import Path
from typing import Any

from lander import numerics
from lander.numerics import TAG_CPU, TAG_LIBRARIES, TAG_NUMERICS, TAG_SIMD, cpu_id
from studies.run_context import CHECKOUT, git_commit  # the provenance's commit line


def machine_description() -> str:
    """``CPU (vendor family F model M stepping S), N cores, OS, Python x.y.z`` of this
    host: the CPU as precisely as its arithmetic needs (two CPUs of one name can differ)."""
    model = str(cpu_id())
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores, {platform.system()}, Python {platform.python_version()}"


def arithmetic(stores: Path, prefix: str, scale: str) -> str:
    """The arithmetic that made a table's numbers, for its provenance: what the stored
    runs of its experiments in the scale's ``stores`` (names ``prefix...`` with ``scale``
    among their parts) record,
    since a table written again from its stores computes nothing itself; this process's
    level where no run is stored (a table computed by the command, as Table 5.2's).

    Runs that did not load torch (a trial's parent run, made by the driver) say less than
    those that trained; they count only where no other run is there."""
    store = stores / "mlflow.db"  # the scale's tracking store (studies.stores' default)
    runs = _stored_runs(f"sqlite:///{store.resolve()}", prefix, scale) if store.is_file() else []
    if not runs:
        return numerics.in_force(load_torch=True).describe()
    tagged = [r for r in runs if TAG_NUMERICS in r]
    computed = [r for r in tagged if numerics.NOT_LOADED not in r.get(TAG_LIBRARIES, "")]
    counted = Counter(
        f"{r[TAG_NUMERICS]}: {r.get(TAG_SIMD, '?')}; {r.get(TAG_LIBRARIES, '?')}; "
        f"on {r.get(TAG_CPU, '?')}"
        for r in (computed or tagged)
    )
    untagged = len(runs) - len(tagged)
    parts = [f"{text} ({n} stored runs)" for text, n in counted.most_common()]
    if untagged:
        parts.append(f"not recorded in {untagged} stored runs (made before it was recorded)")
    return ("mixed: " if len(parts) > 1 else "") + "; ".join(parts)


def _stored_runs(tracking_uri: str, prefix: str, scale: str) -> list[dict[str, Any]]:
    """The tags of every run of the experiments of ``prefix`` at ``scale``."""
    from mlflow.tracking import MlflowClient

    from studies.stores import quiet_artifact_downloads

    quiet_artifact_downloads()
    client = MlflowClient(tracking_uri)
    ids = [
        e.experiment_id
        for e in client.search_experiments()
        if e.name.startswith(prefix) and scale in e.name[len(prefix) :].split("-")
    ]
    if not ids:
        return []
    return [dict(r.data.tags) for r in client.search_runs(ids, max_results=50_000)]


__all__ = ["CHECKOUT", "arithmetic", "git_commit", "machine_description"]
