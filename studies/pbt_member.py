"""One population member: K seeds of a DQN trainer, trained interval by interval.

A member is a :class:`agents.dqn.DQNTrainer` (its seeds stay one batched program) and a
:class:`MemberState`: the episodes reached, the schedule its weights followed
(hyperparameters per stretch of episodes, with the member that trained each stretch),
its lineage (which member it cloned, when) and its score at every interval. Both travel
together in one checkpoint folder (the trainer's own checkpoint files and
:data:`MEMBER_FILE`), which is what Ray Tune moves between members.

The three moves of population-based training, on the trainer's public attributes:

- :func:`train_to`: step until every seed that has not diverged has finished ``n``
  episodes. The seeds step in lockstep, so one ahead of the slowest goes on with the same
  hyperparameters until the slowest gets there; a schedule switches at that step, and
  :func:`replay_schedule` switches at the same rule on other seeds.
- :func:`take_over`: a member restored from its own checkpoint goes on bit for bit; one
  restored from another member's (a clone) keeps the donor's networks, target, optimiser
  and replay memory but forks its random streams (exploration, minibatches, environment
  resets) from a new ``SeedSequence`` of (member, generation, seed), so that it never
  repeats the donor's exploration.
- :func:`apply_hyperparameters`: new values into a trainer in flight, into its config
  (which it reads every step) and its optimiser's parameter groups.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from agents.config import DQNConfig
from agents.dqn import DQNTrainer
from lander.vocabulary import derive_seed
from studies.losses import bootstrap_random_state, seed_loss, trial_loss
from studies.spec_pbt import PERTURBABLE

if TYPE_CHECKING:
    from lander.demo_file import Demonstrations
    from studies.spec import StudySpec

MEMBER_FILE = "pbt_member.json"
"""The member's state beside the trainer's checkpoint in a checkpoint folder."""
#: The optimiser's parameter-group key of each hyperparameter it holds (RMSprop's).
OPTIMISER_KEYS = {"lr": "lr", "rms_alpha": "alpha", "rms_eps": "eps"}


@dataclass
class MemberState:
    """What a member's weights went through, carried in its checkpoints (JSON)."""

    member: int
    """The member whose trainer this is now."""
    episodes: int = 0
    """Every seed that has not diverged has finished this many episodes."""
    schedule: list[dict[str, Any]] = field(default_factory=list)
    """Stretches ``{"from_episodes", "member", "params"}``: the hyperparameters trained
    with from that episode count on, and the member that trained them (a clone inherits
    its donor's stretches)."""
    lineage: list[dict[str, Any]] = field(default_factory=list)
    """Clones ``{"at_episodes", "member", "donor", "generation"}``, oldest first."""
    scores: list[dict[str, Any]] = field(default_factory=list)
    """``{"episodes", "member", "score"}`` at every interval (inherited like the rest)."""

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> MemberState:
        return cls(**json.loads(text))

    def follow(self, params: dict[str, Any]) -> None:
        """Record that the member trains with ``params`` from :attr:`episodes` on (a
        stretch already starting there is replaced: the newest values trained it)."""
        plain = json.loads(json.dumps(params))
        last = self.schedule[-1] if self.schedule else None
        if last is not None and last["params"] == plain and last["member"] == self.member:
            return
        if last is not None and last["from_episodes"] == self.episodes:
            self.schedule.pop()
        self.schedule.append(
            {"from_episodes": self.episodes, "member": self.member, "params": plain}
        )


def apply_hyperparameters(trainer: DQNTrainer, config: DQNConfig) -> None:
    """Give a trainer in flight ``config``'s hyperparameters.

    Raises:
        ValueError: ``config`` changes a field no running trainer can take (a layer size,
            the replay capacity, ...): naming the fields.
    """
    fixed = sorted(
        k
        for k in DQNConfig.model_fields
        if k not in PERTURBABLE and getattr(config, k) != getattr(trainer.config, k)
    )
    if fixed:
        raise ValueError(f"cannot change {fixed} while a member trains")
    trainer.config = config
    for group in trainer.optimizer.param_groups:
        for name, key in OPTIMISER_KEYS.items():
            group[key] = getattr(config, name)


def fork_streams(trainer: DQNTrainer, member: int, generation: int) -> None:
    """New exploration, minibatch and environment-reset streams for every seed, from
    ``SeedSequence`` children of (member, generation, seed)."""
    env_state = trainer.env.get_state()
    rng_states = list(env_state["rng_states"])
    for i, seed in enumerate(trainer.seeds):
        entropy = derive_seed("member-fork", member, generation, seed % 2**32)
        explore, sample, env = np.random.SeedSequence(entropy).spawn(3)
        trainer.explore_rngs[i] = np.random.default_rng(explore)
        trainer.sample_rngs[i] = np.random.default_rng(sample)
        if rng_states[i] is not None:
            rng_states[i] = np.random.default_rng(env).bit_generator.state
    env_state["rng_states"] = rng_states
    trainer.env.set_state(env_state)


def train_to(trainer: DQNTrainer, episodes: int) -> None:
    """Step until every seed that has not diverged has finished ``episodes`` episodes
    (or until every seed is done)."""

    def reached() -> bool:
        counts = zip(trainer.seeds, trainer.episode_count, strict=True)
        return all(n >= episodes for s, n in counts if s not in trainer.diverged)

    while not trainer.finished and not reached():
        trainer.step()


def seed_losses(trainer: DQNTrainer, episodes: int, loss: str, last_n: int) -> dict[int, float]:
    """Each seed's loss on its curve's first ``episodes`` episodes (diverged seeds: none)."""
    returns: dict[int, list[float]] = {}
    for row in trainer.rows:
        returns.setdefault(int(row["seed"]), []).append(float(row["return"]))
    return {
        s: seed_loss(returns[s][:episodes], loss, last_n)
        for s in trainer.seeds
        if s not in trainer.diverged
    }


def member_score(spec: StudySpec, member: int, losses: dict[int, float]) -> float:
    """The member's loss: the upper end of the bootstrap CI of its mean seed loss, as a
    TPE trial's (``inf`` when a seed diverged: the member is then cloned over)."""
    if len(losses) < len(spec.seed_list) or not all(math.isfinite(v) for v in losses.values()):
        return math.inf
    b = spec.bootstrap
    return trial_loss(
        [losses[s] for s in spec.seed_list],
        bootstrap_random_state(spec.sampler.seed, member),
        method=b.method,
        n_resamples=b.n_resamples,
        confidence=b.confidence,
    ).value


def save_member(trainer: DQNTrainer, state: MemberState, folder: str | Path) -> None:
    """The trainer's checkpoint and the member's state into ``folder``."""
    trainer.save_checkpoint(folder)
    (Path(folder) / MEMBER_FILE).write_text(state.to_json())


def load_member(
    folder: str | Path, demos: Demonstrations | None = None
) -> tuple[DQNTrainer, MemberState]:
    """A member's trainer and state as :func:`save_member` wrote them."""
    trainer = DQNTrainer.load_checkpoint(folder, demos)
    return trainer, MemberState.from_json((Path(folder) / MEMBER_FILE).read_text())


def take_over(
    trainer: DQNTrainer,
    state: MemberState,
    member: int,
    interval: int,
    config: DQNConfig,
    params: dict[str, Any],
) -> MemberState:
    """Make a restored trainer member ``member``'s, with ``config`` (see the module
    docstring): a clone forks its streams (generation: the interval it clones at) and
    records its donor; either way the new hyperparameters apply and enter the schedule."""
    if state.member != member:
        generation = state.episodes // interval
        fork_streams(trainer, member, generation)
        if state.lineage and state.lineage[-1]["at_episodes"] == state.episodes:
            state.lineage.pop()  # the same clone again after a resume: the newest counts
        state.lineage.append(
            {
                "at_episodes": state.episodes,
                "member": member,
                "donor": state.member,
                "generation": generation,
            }
        )
        state.member = member
    apply_hyperparameters(trainer, config)
    state.follow(params)
    return state


def replay_schedule(
    spec: StudySpec,
    schedule: Sequence[dict[str, Any]],
    seeds: Sequence[int],
    episodes: int | None = None,
    demos: Demonstrations | None = None,
) -> DQNTrainer:
    """Train fresh ``seeds`` on a member's schedule (the held-out check of a population's
    winner): each stretch's hyperparameters from the step at which every seed has
    finished its first episode count, as the member switched."""
    stretches = sorted(schedule, key=lambda s: int(s["from_episodes"]))
    agent, env = spec.configs(stretches[0]["params"])
    trainer = DQNTrainer(agent, env, list(seeds), episodes or spec.episodes, demos)
    for stretch in stretches[1:]:
        train_to(trainer, int(stretch["from_episodes"]))
        apply_hyperparameters(trainer, spec.configs(stretch["params"])[0])
    trainer.run()
    return trainer


__all__ = [
    "MEMBER_FILE",
    "MemberState",
    "apply_hyperparameters",
    "fork_streams",
    "load_member",
    "member_score",
    "replay_schedule",
    "save_member",
    "seed_losses",
    "take_over",
    "train_to",
]
