"""Make ``fingerprints.json``: the fingerprint of every bundled TPE/grid spec and of the
specs in :data:`EXTRA`, as the code of commit 866fcf4 computes them.

Run from the repository root at 866fcf4:
``python tests/data/spec_fingerprints_v11/make_fixture.py`` (the ``kdemo-grid.toml`` entry
was renamed ``kdemo-grid-866fcf4`` when that file's preset changed). Stored studies compare these
values on resume, so the code must keep producing them (tests/studies/test_spec.py).
"""

from __future__ import annotations

import json
import tomllib
from pathlib import Path
from typing import Any

from studies.spec import parse_spec

HERE = Path(__file__).resolve().parent
SPECS = HERE.parents[2] / "studies" / "specs"

#: Specs that no bundled file covers: PPO through a registered search space, SB3's DQN on a
#: grid, a DQN search space with every ParamSpec field, test_env and batch_total; and
#: kdemo-grid.toml as it was bundled at 866fcf4 (its preset has since become Table 5.3's).
EXTRA: dict[str, dict[str, Any]] = {
    "kdemo-grid-866fcf4": {
        "name": "kdemo-grid",
        "kind": "grid",
        "seeds": 8,
        "episodes": 6000,
        "test_episodes": 500,
        "loss": "reward",
        "batch_total": 104,
        "demos": "runs/demos-raw.npz",
        "agent": {"preset": "raw-reward"},
        "env": {"scenario": "demonstrations", "overrides": {"observation": "raw"}},
        "grid": {"k_demo": [0, 26, 52, 78, 104]},
    },
    "ppo-fn": {
        "name": "p",
        "kind": "tpe",
        "episodes": 3,
        "n_trials": 1,
        "agent": {"preset": "ppo-default", "overrides": {"n_steps": 128}},
        "search_space_fn": "sample_ppo_params",
    },
    "sb3-grid": {
        "name": "s",
        "kind": "grid",
        "episodes": 2,
        "agent": {"preset": "sb3-dqn", "overrides": {"hidden": [16, 16], "batch_size": 16}},
        "grid": {"lr": [1e-4, 2e-4]},
    },
    "dqn-full": {
        "name": "d",
        "kind": "tpe",
        "episodes": 4,
        "n_trials": 3,
        "agent": {"preset": "pretraining"},
        "batch_total": 104,
        "demos": "/somewhere/demos.npz",
        "test_env": {"init_mass_std_kg": 0.0},
        "search_space": {
            "k_demo": {"type": "int", "low": 0, "high": 50, "step": 2},
            "lr": {"type": "float", "low": 1e-5, "high": 1e-3, "log": True},
            "gamma": {"type": "float", "low": 0.9, "high": 0.99, "step": 0.01},
            "hidden_1": {"type": "categorical", "choices": [64, 128]},
            "env.tmax_xy_n": {"type": "float", "low": 5000.0, "high": 12000.0},
        },
    },
}


def fingerprints() -> dict[str, Any]:
    out: dict[str, Any] = {}
    for path in sorted(SPECS.glob("*.toml")):
        data = tomllib.loads(path.read_text())
        if data.get("kind") in ("tpe", "grid"):
            out[path.name] = parse_spec(data, path.name).fingerprint()
    for name, data in EXTRA.items():
        out[name] = parse_spec(data, name).fingerprint()
    return out


if __name__ == "__main__":
    (HERE / "fingerprints.json").write_text(json.dumps(fingerprints(), indent=1, sort_keys=True))
