"""The population's vocabulary: its members, the bounds they are padded to, its waste."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Literal

from agents.config import PRESETS, AgentConfigError, DQNConfig
from agents.population_checks import check_depths, check_members
from agents.search_space import ParamSpec

Layout = Literal["padded", "grouped"]
LAYOUTS = ("padded", "grouped")


@dataclass(frozen=True)
class Member:
    """One trial of a population: its configuration and its seeds.

    Members may have different numbers of seeds (the program's batch is the concatenation
    of every member's seeds); two members may use the same seed numbers (they are
    different trials). Within a member the seeds must be distinct.
    """

    config: DQNConfig
    seeds: tuple[int, ...]


@dataclass(frozen=True)
class PopulationBounds:
    """What every member of a padded program is padded to.

    A member's numbers never depend on its mates because the shapes come from here (the
    search space), not from the population's maxima. Members above a bound are refused.
    """

    hidden: tuple[int, ...]
    """Hidden layer widths (the depth is fixed: every member has ``len(hidden)`` layers)."""
    batch_size: int
    """Most replay transitions per update."""
    k_demo: int
    """Most demonstration transitions per update."""
    replay_capacity: int
    """Replay ring size per seed (each member wraps at its own capacity inside it)."""

    @classmethod
    def from_search_space(
        cls, space: Mapping[str, ParamSpec], base: DQNConfig, batch_total: int | None = None
    ) -> PopulationBounds:
        """The upper bounds of a TPE search space (as ``studies/spec.py`` builds it) over
        ``base`` (the fields the space does not search, e.g. the spec's preset).

        ``hidden_<n>`` bounds layer n (a deeper layer than ``base`` has repeats the last,
        as ``StudySpec.configs`` does); a searched ``preset`` counts every choice's values;
        ``env.*`` entries bound nothing here. ``batch_total`` is a spec's: every trial's
        ``batch_size`` is ``batch_total - k_demo``, so at most ``batch_total``.
        """
        highs: dict[str, list[int]] = {}
        layers = list(base.hidden)
        for name, p in space.items():
            target = p.target(name)
            values = [p.agent_value(v) for v in p.extremes()]
            if target == "preset":
                unknown = [v for v in values if v not in PRESETS]
                if unknown:
                    raise AgentConfigError(
                        f"search_space.{name} = {unknown[0]!r} is not a DQN preset; "
                        f"allowed: {sorted(PRESETS)}"
                    )
                for config in (PRESETS[v] for v in values):
                    for key in ("batch_size", "k_demo", "replay_capacity"):
                        highs.setdefault(key, []).append(getattr(config, key))
                    highs.setdefault("hidden", []).append(max(config.hidden))
            elif target.startswith("hidden_"):
                index = int(target.split("_", 1)[1]) - 1
                while len(layers) <= index:
                    layers.append(layers[-1])
                highs.setdefault(target, []).append(int(max(values)))
            elif target in ("batch_size", "k_demo", "replay_capacity"):
                highs.setdefault(target, []).append(int(max(values)))
        if batch_total is not None:
            highs["batch_size"] = [batch_total]
        hidden = tuple(
            max([*highs.get(f"hidden_{n + 1}", [width]), *highs.get("hidden", [])])
            for n, width in enumerate(layers)
        )
        return cls(
            hidden=hidden,
            **{
                key: max(highs[key]) if key in highs else getattr(base, key)
                for key in ("batch_size", "k_demo", "replay_capacity")
            },
        )

    @classmethod
    def of(cls, members: Sequence[Member]) -> PopulationBounds:
        """The members' own maxima (for tests, and for grouping); one depth required."""
        check_members(members)
        check_depths(members)
        cs = [m.config for m in members]
        return cls(
            hidden=tuple(max(w) for w in zip(*(c.hidden for c in cs), strict=True)),
            batch_size=max(c.batch_size for c in cs),
            k_demo=max(c.k_demo for c in cs),
            replay_capacity=max(c.replay_capacity for c in cs),
        )


@dataclass(frozen=True)
class Waste:
    """Seed-steps of a population run (one seed of one member for one environment step).

    A member that has finished its episodes waits for the others; a fixed-shape program
    (an accelerator's) keeps computing it. ``after_member_finished`` counts those steps;
    ``computed`` counts the steps whose networks the program really evaluated (unless
    ``fixed_shapes``, finished seeds leave the batch, so it is smaller).
    """

    seed_steps: int
    """Every slot's environment steps: number of slots x environment steps."""
    after_member_finished: int
    """Of those, steps taken after the slot's member had finished all its episodes."""
    after_seed_finished: int
    """Of those, steps taken after the slot's own seed had finished (includes the above)."""
    computed: int
    """Slot-steps whose networks were evaluated (acting and learning)."""

    @property
    def fraction(self) -> float:
        """``after_member_finished / seed_steps``: what a fixed-shape program wastes."""
        return self.after_member_finished / self.seed_steps if self.seed_steps else 0.0


@dataclass
class Counts:
    """The running tallies behind :class:`Waste` and :attr:`PopulationTrainer.member_steps`."""

    seed_steps: int = 0
    after_member_finished: int = 0
    after_seed_finished: int = 0
    computed: int = 0
    per_member: list[int] = field(default_factory=list)


def default_bounds(members: Sequence[Member], layout: str) -> PopulationBounds:
    if layout == "padded":
        return PopulationBounds.of(members)
    cs = [m.config for m in members]
    return PopulationBounds(
        hidden=(),
        batch_size=max(c.batch_size for c in cs),
        k_demo=max(c.k_demo for c in cs),
        replay_capacity=max(c.replay_capacity for c in cs),
    )


__all__ = [
    "LAYOUTS",
    "Counts",
    "Layout",
    "Member",
    "PopulationBounds",
    "Waste",
    "default_bounds",
]
