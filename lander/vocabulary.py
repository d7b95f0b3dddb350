"""The names every layer shares: metric keys, artifact file names, run tags, derived seeds.

A name used by more than one module is defined here once and imported, so that a writer
and its readers cannot drift apart. This module sits at the bottom of the package graph
(it imports nothing of ours), so that lander/, agents/, studies/ and dashboards/ can all
use it.

Stored data keep the names they were written with. Anything whose convention changed
carries a *scheme* version: MLflow experiments record :data:`SCHEME_TAG`, and readers
pass the stored scheme to the functions below (``scheme=1`` is the convention of studies
and grids written before the tag existed).
"""

from __future__ import annotations

import numpy as np

# --------------------------------------------------------------------- metric keys

#: Terminal-state metrics of an episode (columns of every per-episode test frame, and
#: the rows of thesis Table 4.4), in table order.
TERMINAL_METRICS: tuple[str, ...] = (
    "xy_position_m",
    "xy_velocity_mps",
    "z_velocity_mps",
    "fuel_kg",
)
#: The altitude r_z at the end of an episode (signed: at or a little below 0 at touchdown).
#: Recorded with every episode; a table that shows it names it (Table A.3).
Z_POSITION = "z_position_m"
#: Row label and unit of each terminal metric in a printed table.
TERMINAL_LABELS: dict[str, tuple[str, str]] = {
    "xy_position_m": ("xy-position", "m"),
    "xy_velocity_mps": ("xy-velocity", "m/s"),
    "z_velocity_mps": ("z-velocity", "m/s"),
    "fuel_kg": ("fuel", "kg"),
}
#: Boolean per-episode outcome columns.
SUCCESS = "success"
GLIDESLOPE_OK = "glideslope_ok"
#: Per-episode columns of a learning curve (one row per seed and episode).
CURVE_COLUMNS: tuple[str, ...] = ("seed", "episode", "return", "steps", "epsilon")

# ------------------------------------------------------------------ artifact names

#: The checkpoint of a DQN run folder, and the one before it (kept as a fallback).
CHECKPOINT_FILE = "checkpoint.pt"
PREVIOUS_CHECKPOINT_FILE = "checkpoint.prev.pt"
#: A pretraining run's networks and replay sample (chapter-6 grid).
PRETRAINED_FILE = "pretrained.pt"
#: A trial's parent-run summary.
TRIAL_SUMMARY_FILE = "trial_summary.md"
#: Per-episode learning curve and test episodes of a run.
CURVE_FILE = "episodes.parquet"
TEST_FILE = "test_episodes.parquet"


def network_file(seed: int, scheme: int | None = None) -> str:
    """File name of the trained network of ``seed`` (any agent kind).

    Scheme 1 (stored data) named a seed run's MLflow artifact ``qnetwork.pt``; every new
    run, folder or artifact uses ``network_seed<k>.pt``.
    """
    if scheme == 1:
        return "qnetwork.pt"
    return f"network_seed{seed}.pt"


#: File names an older version wrote for the same thing, for readers of stored folders.
LEGACY_NETWORK_FILES: tuple[str, ...] = ("qnetwork.pt", "policy_seed{seed}.pt")

# ----------------------------------------------------------------------- run tags

TAG_PREFIX = "lander."
TAG_KIND = "lander.kind"
"""What a run or experiment is: ``trial``, ``seed``, ``pretrain``, ``init``, ``cell``, or
an experiment's study kind."""
TAG_STUDY = "lander.study"
TAG_TRIAL = "lander.trial"
TAG_SEED = "lander.seed"
TAG_STATE = "lander.state"
TAG_INTERRUPTED = "lander.interrupted"
TAG_FAIL_REASON = "lander.fail_reason"
TAG_DIVERGED = "lander.diverged"
TAG_NODE = "lander.node"
TAG_OPTUNA_STORAGE = "lander.optuna_storage"
TAG_PRETRAIN = "lander.pretrain"
TAG_PRETRAIN_RUN = "lander.pretrain_run"
TAG_INIT = "lander.init"
TAG_PRUNED = "lander.pruned"
TAG_PARENT = "mlflow.parentRunId"
"""MLflow's own tag that nests a run under its parent in the UI."""
SCHEME_TAG = "lander.scheme"
"""Experiment tag: the :data:`SCHEME` its runs were written with (absent: scheme 1)."""

#: Run kinds (values of :data:`TAG_KIND` on runs).
RUN_TRIAL = "trial"
RUN_SEED = "seed"
RUN_PRETRAIN = "pretrain"
RUN_INIT = "init"
RUN_CELL = "cell"

# ------------------------------------------------------------------ derived seeds

#: The convention of everything new. 2: seeds derived through ``SeedSequence``; 3: an
#: EQLM agent stops updating when its own episodes end, so that a cell's numbers do not
#: depend on the cells that share its batch (stored scheme-1 and -2 grids keep updating
#: every agent until the batch ends, and resume to the numbers they were written with);
#: 4: the thesis's definitions of §6.3.2 and Eq. 4.5 (below).
SCHEME = 4
ISOLATED_AGENTS_SCHEME = 3
"""The first scheme whose EQLM agents update only while they fly their own episodes."""
THESIS_DEFINITIONS_SCHEME = 4
"""The first scheme whose EQLM agents draw their k_agent online samples from the agent's
memory and the demonstrations together (§6.3.2), and whose environments take the
glideslope over the states above ``EnvConfig.gs_floor_m`` and bound Appendix A's target
velocity to its fit (``EnvConfig.target_velocity_bounds_m``). Studies stored earlier
resume with their own definitions."""


def stored_scheme(tags: dict[str, str] | None) -> int:
    """The scheme of an experiment from its tags (no tag: written before it existed)."""
    value = (tags or {}).get(SCHEME_TAG)
    return int(value) if value is not None else 1


#: Purposes of derived seeds: the first word of every ``SeedSequence`` entropy, so that
#: two purposes never share a stream. Append new purposes; never renumber.
PURPOSE = {
    "replay-sample": 1,  # the random replay memory of a pretraining run (chapter-6 grid)
    "eqlm-init": 2,  # an EQLM agent's initialisation draw
    "eqlm-update": 3,  # an EQLM agent's online-update stream
    "sb3-env": 4,  # the vector envs of one SB3 seed
    "changed-env": 5,  # the changed-environment study's test episodes
    "bootstrap": 6,  # a trial's bootstrap resamples
    "member-fork": 7,  # a population member's streams after it clones another
    "eqlm-env": 8,  # a grid cell's online-training episodes (pretrain, init, seed)
    "eqlm-test-env": 9,  # a grid cell's test episodes (pretrain, init, seed)
    "changed-env-update": 10,  # a changed-environment agent's online-update stream
    "changed-env-train": 11,  # its online-training episodes (pretrain, init, seed, exponent)
    "online-landing": 12,  # the optimiser's landing of an online EQLM episode (env seed, episode)
    "validation-bootstrap": 13,  # a held-out validation's bootstrap resamples (trial, seeds)
}


def derive_seed(purpose: str, *path: int) -> int:
    """A 32-bit seed for ``purpose`` at ``path`` (e.g. ``("eqlm-init", pretrain, init)``).

    Distinct purposes and paths give independent streams (``SeedSequence`` hashing), and the
    value depends on nothing but its arguments, so a seed's numbers never depend on which
    other seeds share its batch.
    """
    if purpose not in PURPOSE:
        raise ValueError(f"unknown seed purpose {purpose!r}; known: {sorted(PURPOSE)}")
    if any(int(p) < 0 for p in path):
        raise ValueError(f"seed path {path!r}: entries must be >= 0")
    entropy = [PURPOSE[purpose], *(int(p) for p in path)]
    return int(np.random.SeedSequence(entropy).generate_state(1)[0])


def derive_rng(purpose: str, *path: int) -> np.random.Generator:
    """A generator seeded by :func:`derive_seed`."""
    return np.random.default_rng(derive_seed(purpose, *path))


# ------------------------------------------- run metrics and artifacts the report reads

#: Each terminal metric by name, for a reader that picks one (a figure's axis).
XY_POSITION, XY_VELOCITY, Z_VELOCITY, FUEL = TERMINAL_METRICS
#: A seed run's artifact: one greedy test episode's trajectory.
TRAJECTORY_FILE = "example_trajectory.parquet"
#: Prefix of a run's test statistics: ``test_mean_xy_position_m``, ``test_success_rate``.
TEST_PREFIX = "test_"
#: A trial run's loss (MLflow metric key).
LOSS = "loss"
#: A run's per-episode return (MLflow metric history, one step per episode).
EPISODE_RETURN = "episode_return"
#: Test rates recorded beside the terminal statistics (as ``test_<rate>``).
SUCCESS_RATE = "success_rate"
GLIDESLOPE_RATE = "glideslope_rate"
#: Reward-hacking counts (``lander.stats.reward_hacking``) and the number of test episodes
#: they count over, which a run may record as ``test_<count>`` metrics.
HACKING_COUNTS: tuple[str, ...] = ("landed", "truncated", "hard_landings")
EPISODE_COUNT = "episodes"


# --------------------------------------------- names the study engine's runs carry

#: A seed run's test table (markdown) and learning-curve figure (MLflow artifacts).
TEST_TABLE_FILE = "test_table.md"
LEARNING_CURVE_FILE = "learning_curve.png"
#: Prefix of a run's per-episode metric histories (``episode_return``, ``episode_steps``).
PARAM_PREFIX = "param."
"""A trial run's MLflow params: its search or grid parameters under this prefix."""
EPISODE_PREFIX = "episode_"
#: A diverged seed run's metric: the episode at which its values stopped being finite.
DIVERGED_AT = "diverged_at_episode"
#: A trial run's metric per seed: ``seed_loss_<seed>``.
SEED_LOSS_PREFIX = "seed_loss_"

# ------------------------------------------ names of a held-out validation's runs

#: Run kinds of ``lander validate`` (values of :data:`TAG_KIND`): a validated trial's
#: parent run (its seed runs keep the kind ``seed``, parented to it), and the run that
#: holds a validation's table.
RUN_VALIDATION = "validation"
RUN_VALIDATION_SUMMARY = "validation-summary"
TAG_VALIDATION = "lander.validation"
"""A validation's key (held-out seeds, episodes, test episodes), on its parent runs, their
seed runs and its summary run: what a rerun of the same command looks up."""
TAG_VALIDATED_RUN = "lander.validated_run"
"""A validation parent run's link: the MLflow run id of the trial it trained again."""
TAG_TUNING_RANK = "lander.tuning_rank"
"""A validation parent run's trial's rank by the study loss (1: the study's best)."""
TAG_TOP_K = "lander.top_k"
"""A validation summary run's K: how many of the study's best trials it tabulates."""
#: A validation parent run's copy of its trial's tuning loss: ``tuning_loss``,
#: ``tuning_loss_mean``, ``tuning_loss_ci_low``, ``tuning_loss_ci_high``.
TUNING_PREFIX = "tuning_"
#: A validation summary run's table, as markdown and as data (JSON).
VALIDATION_TABLE_FILE = "validation_table.md"
VALIDATION_ROWS_FILE = "validation_table.json"

# ------------------------------------------ names of a population study's runs

# A PBT member is recorded as a TPE trial is (a parent run of kind ``trial`` with
# ``lander.trial = <member>``, a child run per seed), so every reader of trials reads
# members too. What only a population has: the schedule a member's weights followed and
# its lineage, as parent-run artifacts, metric histories and a tag.
SCHEDULE_FILE = "pbt_schedule.json"
"""A member's schedule: ``[{"from_episodes", "member", "params"}, ...]``."""
LINEAGE_FILE = "pbt_lineage.json"
"""A member's lineage: ``[{"at_episodes", "member", "donor", "generation"}, ...]``."""
SCORES_FILE = "pbt_scores.json"
"""A member's score at every interval: ``[{"episodes", "member", "score"}, ...]``."""
SCHEDULE_PREFIX = "schedule."
"""Metric histories of a member's parent run: ``schedule.<param>`` at step = the episode
count from which the value trained."""
SCORE_METRIC = "pbt_score"
"""The member's score (the study loss on its curves so far) at step = episodes."""
CLONED_FROM_METRIC = "pbt_cloned_from"
"""Every clone of a member as it happens: the donor's index at step = the episode count
(the lineage artifact keeps only the clones its final weights descend from)."""
TAG_LINEAGE = "lander.pbt.lineage"
"""A member's lineage in words: ``3 cloned 2 at 20; 1 cloned 3 at 40`` (``-``: none)."""
TAG_SCHEDULER = "lander.pbt.scheduler"
"""``pbt`` or ``pb2``."""
TUNE_FOLDER = "tune"
"""Ray Tune's own storage, under the study root: ``ROOT/tune/<study>``."""
