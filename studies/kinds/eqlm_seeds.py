"""The seeds of the EQLM grid's agents and of the changed-environment study, per scheme.

Scheme 2 (every new grid) derives each seed through :func:`lander.vocabulary.derive_seed`
from its purpose and its place (pretraining run, initialisation, update seed), so that no
two streams share a seed however large the grid. Scheme 1 is the arithmetic a grid stored
before the scheme tag was written with; such a grid keeps it, so that it resumes (and its
changed-environment study reruns) to the same numbers. The driver computes every seed and
passes it to the worker as plain data; no worker does seed arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

from lander.vocabulary import derive_seed


@dataclass(frozen=True)
class AgentSeeds:
    """One EQLM agent's streams: its initialisation draw, its online updates, and the
    episodes it trains and tests on."""

    init: int
    update: int
    train_env: int
    test_env: int


@dataclass(frozen=True)
class GridSeeds:
    """The seeds of a grid written with ``scheme`` (1: stored before the tag, 2: new)."""

    scheme: int

    def replay_sample(self, pretrain: int) -> int:
        """The random-policy replay memory sampled for pretraining run ``pretrain``."""
        if self.scheme == 1:
            return 10_000 + pretrain
        return derive_seed("replay-sample", pretrain)

    def init(self, pretrain: int, init: int) -> int:
        """The initialisation draw of the agents (pretrain, init), in the grid and in the
        changed-environment study alike."""
        if self.scheme == 1:
            return pretrain * 1000 + init
        return derive_seed("eqlm-init", pretrain, init)

    def cell(self, pretrain: int, init: int, seed: int) -> AgentSeeds:
        """Grid cell (pretrain, init, seed)."""
        if self.scheme == 1:
            update = pretrain * 1_000_000 + init * 1000 + seed
            return AgentSeeds(self.init(pretrain, init), update, update, update + 500_000_000)
        return AgentSeeds(
            self.init(pretrain, init),
            derive_seed("eqlm-update", pretrain, init, seed),
            derive_seed("eqlm-env", pretrain, init, seed),
            derive_seed("eqlm-test-env", pretrain, init, seed),
        )

    def changed(self, pretrain: int, init: int, seed: int, exponent: int) -> AgentSeeds:
        """Update seed ``seed`` of the changed-environment study of agent (pretrain, init),
        trained for 2^``exponent`` episodes (the test episodes do not depend on it)."""
        if self.scheme == 1:  # update seeds apart from the grid's; one test set for all
            update = pretrain * 1_000_000 + init * 1000 + 10_000 + seed
            test = 20_000_000 + seed
            return AgentSeeds(self.init(pretrain, init), update, test + exponent, test)
        return AgentSeeds(
            self.init(pretrain, init),
            derive_seed("changed-env-update", pretrain, init, seed),
            derive_seed("changed-env-train", pretrain, init, seed, exponent),
            derive_seed("changed-env", pretrain, init, seed),
        )


__all__ = ["AgentSeeds", "GridSeeds"]
