"""What one piece of reproduction work costs: counts, and wall time on this machine.

The estimates come from a throughput model measured on the project's 2-core development
machine (BENCHMARKS.md): they are for planning which budget fits in a session, not
promises. A network's cost is taken relative to the reward-optimised set on the shaped
state (150-65-165, k = 104), in proportion to its weights times its minibatch for the
70 % of a training step spent in the network.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

CORES = 2
"""Cores of the machine the reduced scale is sized for."""
DQN_STEPS_PER_S_ONE_SEED = 650.0
"""Training env steps/s of one DQN seed alone on one core (benchmarks/dqn_throughput.py)."""
DQN_STEPS_PER_S_BATCH = 2000.0
"""Seed-steps/s in total of 8 or more seeds batched on one core (same benchmark; an
8-seed 4000-episode run took about 85 minutes)."""
TEST_STEPS_PER_S = 50_000.0
"""Greedy test env steps/s on one core (about 70,000 measured on 500 episodes)."""
PPO_STEPS_PER_S = 1500.0
"""PPO training env steps/s of one seed on one core (benchmarks/dqn_vs_ppo.py)."""
EQLM_STEPS_PER_S = 4000.0
"""Agent-steps/s of EQLM cells, 8 per process (benchmarks/grid_throughput.py)."""
GUIDANCE_S_PER_SOLVE = 0.25
"""One optimal-control problem with its time-of-flight search (benchmarks/guidance.py)."""


def dqn_steps_per_s(batched_seeds: int, cost: float = 1.0) -> float:
    """Seed-steps/s of ``batched_seeds`` seeds in one process, for a network ``cost`` times
    the reference's: linear between one seed and the 8-seed plateau."""
    k = min(max(batched_seeds, 1), 8)
    total = (
        DQN_STEPS_PER_S_ONE_SEED + (DQN_STEPS_PER_S_BATCH - DQN_STEPS_PER_S_ONE_SEED) * (k - 1) / 7
    )
    return total / cost


@dataclass(frozen=True)
class Work:
    """One piece of work an ID needs at one scale."""

    what: str
    """What runs, in a line (a preset, a spec file, a function)."""
    counts: tuple[tuple[str, int], ...]
    """(name, count) in reading order, e.g. (("seeds", 8), ("episodes", 4000))."""
    core_minutes: float
    lanes: int = 1
    """How many processes it can keep busy at once."""

    def count(self, name: str) -> int:
        """A count by name (0 when the work has none)."""
        return dict(self.counts).get(name, 0)

    def counted(self, name: str) -> str:
        """A count with its name, singular for one: ``8 seeds``, ``1 seed``."""
        n = self.count(name)
        return f"{n} {name[:-1] if n == 1 and name.endswith('s') else name}"

    def describe(self) -> str:
        """``what: 8 seeds x 4000 episodes, 5000 test episodes`` and so on."""
        return f"{self.what}: " + ", ".join(self.counted(name) for name, n in self.counts if n)

    @property
    def wall_minutes(self) -> float:
        """Wall time with its lanes spread over the machine's cores."""
        return self.core_minutes / min(self.lanes, CORES)


def wall_minutes(works: tuple[Work, ...]) -> float:
    """Wall time of works run side by side on :data:`CORES` cores: the longer of the
    total spread over the cores and the slowest single lane."""
    if not works:
        return 0.0
    total = sum(w.core_minutes for w in works) / CORES
    return max(total, max(w.core_minutes / w.lanes for w in works))


def dqn(
    what: str,
    seeds: int,
    episodes: int,
    test_episodes: int,
    cost: float = 1.0,
    steps_per_episode: float = 300.0,
) -> Work:
    """Training ``seeds`` DQN seeds (in batches of 8) and testing every seed."""
    lanes = math.ceil(seeds / 8)
    train = seeds * episodes * steps_per_episode / dqn_steps_per_s(math.ceil(seeds / lanes), cost)
    test = seeds * test_episodes * steps_per_episode / TEST_STEPS_PER_S
    counts = (("seeds", seeds), ("episodes", episodes), ("test episodes", test_episodes))
    return Work(what, counts, (train + test) / 60, lanes)


def study(
    what: str,
    trials: int,
    seeds: int,
    episodes: int,
    test_episodes: int,
    cost: float = 1.0,
    in_flight: int = 2,
) -> Work:
    """A TPE study: ``trials`` trials of ``seeds`` batched seeds, ``in_flight`` at once; then
    the chosen trial trained again on its own (the other cores idle meanwhile, so they are
    counted) and its seeds tested."""
    trial = seeds * episodes * 300.0 / dqn_steps_per_s(seeds, cost)
    train = (trials + in_flight) * trial
    test = seeds * test_episodes * 300.0 / TEST_STEPS_PER_S
    counts = (
        ("trials", trials),
        ("seeds", seeds),
        ("episodes", episodes),
        ("test episodes", test_episodes),
    )
    return Work(what, counts, (train + test) / 60, in_flight)


def ppo(what: str, seeds: int, episodes: int, test_episodes: int) -> Work:
    """PPO seeds, one process each."""
    train = seeds * episodes * 300.0 / PPO_STEPS_PER_S
    test = seeds * test_episodes * 300.0 / TEST_STEPS_PER_S
    counts = (("seeds", seeds), ("episodes", episodes), ("test episodes", test_episodes))
    return Work(what, counts, (train + test) / 60, seeds)


def eqlm(
    what: str, counts: tuple[tuple[str, int], ...], agent_episodes: int, descents: int = 0
) -> Work:
    """EQLM agents flying ``agent_episodes`` episodes in all (371 steps each, §6.3.5), and
    ``descents`` optimal-control solves (10 m descents, open-loop flights)."""
    seconds = agent_episodes * 371.0 / EQLM_STEPS_PER_S + descents * GUIDANCE_S_PER_SOLVE
    return Work(what, counts, seconds / 60, CORES)


def fixed(what: str, counts: tuple[tuple[str, int], ...], seconds: float) -> Work:
    """Work of a known duration on one core (optimiser runs, timings)."""
    return Work(what, counts, seconds / 60, 1)


__all__ = [
    "CORES",
    "DQN_STEPS_PER_S_BATCH",
    "DQN_STEPS_PER_S_ONE_SEED",
    "EQLM_STEPS_PER_S",
    "GUIDANCE_S_PER_SOLVE",
    "PPO_STEPS_PER_S",
    "TEST_STEPS_PER_S",
    "Work",
    "dqn",
    "dqn_steps_per_s",
    "eqlm",
    "fixed",
    "ppo",
    "study",
    "wall_minutes",
]
