"""The names a population study writes and its readers (the report) read.

A member is recorded as a TPE trial is (a parent run tagged ``lander.kind = trial`` and
``lander.trial = <member>``, one child run per seed with its curves), so that every reader
of trials (report, Pareto) reads members too. What only a population has is named here:
the schedule each member's weights followed and its lineage, as parent-run artifacts,
metric histories and a tag.
"""

from __future__ import annotations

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


def lineage_text(lineage: list[dict[str, int]]) -> str:
    """A lineage as :data:`TAG_LINEAGE` holds it."""
    if not lineage:
        return "-"
    return "; ".join(f"{c['member']} cloned {c['donor']} at {c['at_episodes']}" for c in lineage)


__all__ = [
    "CLONED_FROM_METRIC",
    "LINEAGE_FILE",
    "SCHEDULE_FILE",
    "SCHEDULE_PREFIX",
    "SCORES_FILE",
    "SCORE_METRIC",
    "TAG_LINEAGE",
    "TAG_SCHEDULER",
    "TUNE_FOLDER",
    "lineage_text",
]
