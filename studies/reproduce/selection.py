"""The thesis's rules for which trained agent a table shows (never its test result).

Chapter 4 shows, per hyperparameter set, the run with the lowest value of the study's own
loss (Eq. 4.19 for the area-optimised set, Eq. 4.20 for the reward-optimised one).
Chapter 5 and Appendix A show the run with the highest mean return over its last 100
training episodes (§5.4.4, §A.3). Chapter 6 selects from the Pareto front of test
statistics, as the thesis did, and then tests the chosen agent on fresh episodes.
Our tables show the chosen agent and all seeds pooled.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from numpy.typing import ArrayLike


@dataclass(frozen=True)
class Rule:
    """How the thesis picked the agent a table shows."""

    key: str
    text: str
    """One line, for the listing and the table's notes."""
    loss: str | None = None
    """The seed loss of :func:`studies.losses.seed_loss` it minimises, if it is one."""
    last_n: int = 500


RULES: dict[str, Rule] = {
    r.key: r
    for r in (
        Rule("area", "the seed with the lowest area loss of its learning curve (Eq. 4.19)", "area"),
        Rule(
            "reward",
            "the seed with the highest mean return over its last 500 training episodes (the "
            "lowest final-reward loss of Eq. 4.20, which is that mean negated)",
            "reward",
        ),
        Rule(
            "last-100",
            "the seed with the highest mean return over its last 100 training episodes (§5.4.4)",
            "reward_last_n",
            100,
        ),
        Rule(
            "trial-loss",
            "the trial with the lowest study loss, the upper end of the 95% bootstrap interval "
            "of its seeds' mean loss (§4.3.1)",
        ),
        Rule(
            "pareto",
            "the Pareto front of mean and maximum terminal position and velocities over the "
            "test episodes (the thesis's own selection, §6.3.2); carried on: the pair with "
            "most front members, then the member with the lowest mean z-velocity",
        ),
        Rule("carried", "the agents chosen for Tables 6.2-6.3, tested on fresh episodes"),
        Rule("none", "nothing trained (the optimiser, a timing or a fixed computation)"),
    )
}


def best_seed(returns_by_seed: Mapping[int, ArrayLike], rule: Rule) -> int:
    """The seed ``rule`` picks from the seeds' learning curves (lowest loss; on a tie,
    the lowest seed).

    Raises:
        ValueError: for a rule that is not a seed loss, or no seeds.
    """
    from studies.losses import seed_loss  # scipy.stats: loaded when a seed is picked

    if rule.loss is None:
        raise ValueError(f"rule {rule.key!r} does not pick a seed by its learning curve")
    if not returns_by_seed:
        raise ValueError("best_seed needs at least one seed's learning curve")
    losses = {s: seed_loss(r, rule.loss, rule.last_n) for s, r in returns_by_seed.items()}
    return min(sorted(losses), key=lambda s: losses[s])


__all__ = ["RULES", "Rule", "best_seed"]
