"""DQN (Algorithm 1) and DQN with demonstrations (Algorithm 2), K seeds at once.

Read top to bottom: :class:`DQNTrainer` builds K environments (one vector env), K networks
(batched weights), K replay memories (one tensor) and four random streams per seed; then
:meth:`DQNTrainer.run` repeats, every environment step,

    select epsilon-greedy actions -> step the envs -> store transitions ->
    one minibatch update per seed -> copy to the target networks every C steps

until every seed has finished its episodes. Seeds never share anything that affects their
numbers: the loss is the sum over seeds of each seed's mean squared TD error, so a seed's
gradient is that of its own loss, and on CPU a seed trains bit for bit the same whether
alone (K = 1) or in a batch (tested).

The update is written out by hand (issue 17): the gradients are autograd's own formulas
(:func:`agents.qnet.backward`) and the RMSprop step torch's own, applied to all weights at
once (:class:`agents.qnet.FlatRMSprop`), so on CPU the numbers are bit for bit those of
``loss.backward(); optimizer.step()`` (tested against runs of the code before) in less
time. The networks, their optimiser and the replay memories live on ``device``; the
environments stay batched numpy on the host.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
import pandas as pd
import torch

from agents.config import AgentConfigError, DQNConfig
from agents.qnet import FlatRMSprop, Params, backward, forward, forward_train, init_params
from agents.replay import Batch, DemoMemory, ReplayMemory
from lander.config import EnvConfig, stored_env
from lander.core import TERMINAL_KEYS
from lander.demo_file import Demonstrations
from lander.vector import PoweredDescentVectorEnv
from lander.vocabulary import CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE

CHECKPOINT_FORMAT = 1


class CheckpointError(ValueError):
    """A checkpoint that cannot be read; the message names the file."""


@dataclass(frozen=True)
class SeedStreams:
    """A seed's independent random streams (SeedSequence children, so never overlapping)."""

    init: np.random.Generator
    explore: np.random.Generator
    sample: np.random.Generator
    env_seed: int


def seed_streams(seed: int) -> SeedStreams:
    """The random streams of one seed: network init, exploration, minibatches, environment."""
    init, explore, sample, env = np.random.SeedSequence(seed).spawn(4)
    return SeedStreams(
        np.random.default_rng(init),
        np.random.default_rng(explore),
        np.random.default_rng(sample),
        int(env.generate_state(1)[0]),
    )


@dataclass
class TrainResult:
    """What a training run produces."""

    episodes: pd.DataFrame
    """One row per seed and episode: return, steps, epsilon, mean_loss, terminal stats."""
    params: Params
    """Final online networks, batched over ``seeds``."""
    seeds: list[int]
    config: DQNConfig
    env_config: EnvConfig
    diverged: dict[int, int]
    """Seed -> episode during which its loss or Q-values became non-finite."""


class DQNTrainer:
    """Trains K seeds of one DQN configuration in lockstep (see the module docstring).

    Args:
        config: hyperparameters.
        env_config: the environment (discrete actions).
        seeds: one integer per seed; seed s always produces the same run.
        n_episodes: training episodes per seed.
        demos: demonstration transitions (required when ``config.k_demo > 0``).
        device: where the networks, optimiser and replay memories live (``"cpu"``,
            ``"cuda"``, ``"mps"``); only CPU promises numbers bit for bit the same as
            before and across machines of one CPU type.
    """

    def __init__(
        self,
        config: DQNConfig,
        env_config: EnvConfig,
        seeds: Sequence[int],
        n_episodes: int,
        demos: Demonstrations | None = None,
        device: torch.device | str = "cpu",
    ) -> None:
        if not seeds or len(set(seeds)) != len(seeds):
            raise AgentConfigError(f"seeds = {list(seeds)!r}; allowed: distinct integers")
        if not (isinstance(n_episodes, int) and n_episodes >= 1):
            raise AgentConfigError(f"n_episodes = {n_episodes!r}; allowed: an integer >= 1")
        if config.k_demo > 0 and demos is None:
            raise AgentConfigError(
                f"k_demo = {config.k_demo} needs a demonstration file (--demos FILE)"
            )
        if demos is not None:
            demos.check_compatible(env_config)
        self.config = config
        self.env_config = env_config
        self.seeds = [int(s) for s in seeds]
        self.n_episodes = n_episodes
        self.device = torch.device(device)
        k = len(self.seeds)
        streams = [seed_streams(s) for s in self.seeds]
        self.explore_rngs = [s.explore for s in streams]
        self.sample_rngs = [s.sample for s in streams]
        self.env = PoweredDescentVectorEnv(k, config=env_config)
        self.obs, _ = self.env.reset(seed=[s.env_seed for s in streams])
        self.n_actions = self.env.actions.n
        sizes = [env_config.obs_dim, *config.hidden, self.n_actions]
        initial = [p.to(self.device) for p in init_params(sizes, [s.init for s in streams])]
        self._rmsprop = FlatRMSprop(initial, config.lr, config.rms_alpha, config.rms_eps)
        self.params = self._rmsprop.params  # views of one buffer
        self.target = [p.detach().clone() for p in self.params]
        self.memory = ReplayMemory(k, config.replay_capacity, env_config.obs_dim, self.device)
        self.demos = (
            None
            if demos is None
            else DemoMemory(
                demos.obs,
                demos.action,
                demos.reward,
                demos.next_obs,
                demos.terminated,
                device=self.device,
            )
        )
        self.global_step = 0
        self.episode_count = [0] * k
        self.active = [True] * k
        self.diverged: dict[int, int] = {}
        self._loss_sum = [0.0] * k
        self._updates = [0] * k
        self.rows: list[dict[str, Any]] = []
        self._mask_key: tuple[bool, ...] = ()
        self._mask = torch.ones(k, dtype=torch.bool)

    # ---------------------------------------------------------------- acting

    def epsilons(self) -> list[float]:
        return [self.config.epsilon(ep) for ep in self.episode_count]

    def act(self, obs: np.ndarray, epsilons: Sequence[float] | None = None) -> np.ndarray:
        """Epsilon-greedy actions, one per seed; every seed draws u and a random action.

        ``epsilons`` are :meth:`epsilons` (computed here when not given).
        """
        with torch.no_grad():
            q = forward(self.params, torch.from_numpy(obs).to(self.device)[:, None, :])
        greedy = q[:, 0].argmax(dim=1).tolist()
        eps = self.epsilons() if epsilons is None else epsilons
        actions = np.empty(len(self.seeds), dtype=np.int64)
        for i, rng in enumerate(self.explore_rngs):
            u, random_action = rng.random(), rng.integers(self.n_actions)
            actions[i] = random_action if u < eps[i] else greedy[i]
        return actions

    # --------------------------------------------------------------- learning

    def sample_batch(self) -> Batch:
        c = self.config
        index = np.stack(
            [rng.integers(0, self.memory.size, c.batch_size) for rng in self.sample_rngs]
        )
        batch = self.memory.gather(torch.from_numpy(index))
        if self.demos is not None and c.k_demo > 0:
            demo_index = np.stack(
                [rng.integers(0, self.demos.size, c.k_demo) for rng in self.sample_rngs]
            )
            batch = Batch.cat(batch, self.demos.gather(torch.from_numpy(demo_index)))
        return batch

    def td_loss(self, batch: Batch) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-seed mean squared TD error (Eq. 2.10) and per-seed finiteness of Q."""
        with torch.no_grad():
            per_seed, finite, _ = self._td_error(forward(self.params, batch.obs), batch)
        return per_seed, finite

    def _td_error(
        self, q: torch.Tensor, batch: Batch
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Per-seed loss, per-seed finiteness of the Q-values ``q`` and the TD errors."""
        q_sa = q.gather(2, batch.action[:, :, None])[:, :, 0]
        q_next = forward(self.target, batch.next_obs).amax(dim=2)
        y = batch.reward + self.config.gamma * (1.0 - batch.done) * q_next
        td = y - q_sa
        per_seed = (td * td).mean(dim=1)
        # max |Q| is finite exactly when every Q is (amax propagates NaN), in one reduction.
        finite = torch.isfinite(per_seed) & torch.isfinite(q.abs().flatten(1).amax(dim=1))
        return per_seed, finite, td

    def update(self) -> None:
        """One RMSprop step on the loss sum over active seeds of each seed's TD loss.

        Written out (see the module docstring): the gradient of that loss with respect to
        the Q-values, step by step as autograd takes it (sum, where, mean, square,
        subtraction, gather), then :func:`agents.qnet.backward` and RMSprop's step.
        """
        batch = self.sample_batch()
        with torch.no_grad():
            q, inputs = forward_train(self.params, batch.obs)
            per_seed, finite, td = self._td_error(q, batch)
            for i, ok in enumerate(finite.tolist()):
                if self.active[i] and not ok:
                    self.active[i] = False
                    self.diverged[self.seeds[i]] = self.episode_count[i] + 1
            active = self._active_mask()
            grad_seed = torch.where(active, torch.ones_like(per_seed), 0.0)
            grad_sq = grad_seed.unsqueeze(1).expand(td.shape) / td.shape[1]
            grad_td = grad_sq * td
            grad_td = grad_td + grad_td  # both factors of td * td
            index = batch.action[:, :, None]
            grad_q = torch.zeros_like(q).scatter_add_(2, index, (-grad_td)[:, :, None])
            grads = self._rmsprop.grads
            backward(self.params, inputs, grad_q, grads)
            if not all(self.active):
                for g in grads:
                    g[~active] = 0.0  # finished or diverged seeds stay exactly as they are
            self._rmsprop.step()
        values = per_seed.tolist()
        for i in range(len(self.seeds)):
            if self.active[i]:
                self._loss_sum[i] += values[i]
                self._updates[i] += 1

    def _active_mask(self) -> torch.Tensor:
        key = tuple(self.active)
        if key != self._mask_key:
            self._mask_key, self._mask = key, torch.tensor(key, device=self.device)
        return self._mask

    # ------------------------------------------------------------------- loop

    def step(self) -> None:
        """One environment step for every seed, with its update and target sync."""
        c = self.config
        epsilons = self.epsilons()
        actions = self.act(self.obs, epsilons)
        next_obs, reward, terminated, truncated, info = self.env.step(actions)
        done = terminated | (truncated & (not c.bootstrap_truncation))
        self.memory.add(self.obs, actions, reward, info["final_obs"], done)
        self.obs = next_obs
        self.global_step += 1
        if self.memory.size >= max(c.batch_size, 1):
            self.update()
        if self.global_step % c.target_sync_steps == 0:
            self.target = [p.detach().clone() for p in self.params]
        for i in np.flatnonzero(info["_terminal"]):
            if self.active[i]:
                self._finish_episode(int(i), info["terminal"], epsilons[i])

    def _finish_episode(self, i: int, terminal: dict[str, np.ndarray], epsilon: float) -> None:
        self.episode_count[i] += 1
        row: dict[str, Any] = {
            "seed": self.seeds[i],
            "episode": self.episode_count[i],
            "return": float(terminal["episode_return"][i]),
            "steps": int(terminal["episode_steps"][i]),
            "epsilon": epsilon,
            "mean_loss": self._loss_sum[i] / self._updates[i] if self._updates[i] else float("nan"),
        }
        for key in TERMINAL_KEYS:
            if key not in ("episode_return", "episode_steps"):
                row[key] = terminal[key][i].item()
        self.rows.append(row)
        self._loss_sum[i], self._updates[i] = 0.0, 0
        if self.episode_count[i] >= self.n_episodes:
            self.active[i] = False

    @property
    def optimizer(self) -> torch.optim.RMSprop:
        """torch's RMSprop over :attr:`params`; its ``state_dict`` is the checkpoint's and
        its ``param_groups`` the hyperparameters of the next update (made on first use)."""
        return self._rmsprop.optimizer

    @property
    def finished(self) -> bool:
        return not any(self.active)

    def run(
        self,
        max_steps: int | None = None,
        checkpoint_dir: str | Path | None = None,
        checkpoint_every_steps: int = 50_000,
        progress: Callable[[DQNTrainer, float], None] | None = None,
        progress_every_steps: int = 500,
    ) -> bool:
        """Train until every seed is done (or ``max_steps`` more steps); True when done.

        Writes a checkpoint every ``checkpoint_every_steps`` steps and when it returns if
        ``checkpoint_dir`` is given; ``progress(trainer, steps_per_s)`` is called regularly.
        """
        start_step, t0 = self.global_step, time.perf_counter()
        last_t, last_step = t0, self.global_step
        while not self.finished and (
            max_steps is None or self.global_step - start_step < max_steps
        ):
            self.step()
            if checkpoint_dir is not None and self.global_step % checkpoint_every_steps == 0:
                self.save_checkpoint(checkpoint_dir)
            if progress is not None and self.global_step % progress_every_steps == 0:
                now = time.perf_counter()
                progress(self, (self.global_step - last_step) / max(now - last_t, 1e-9))
                last_t, last_step = now, self.global_step
        if checkpoint_dir is not None:
            self.save_checkpoint(checkpoint_dir)
        return self.finished

    def result(self) -> TrainResult:
        return TrainResult(
            episodes=curve_frame(self.rows),
            params=[p.detach().to("cpu", copy=True) for p in self.params],
            seeds=list(self.seeds),
            config=self.config,
            env_config=self.env_config,
            diverged=dict(self.diverged),
        )

    # ------------------------------------------------------------ checkpoints

    def state_dict(self) -> dict[str, Any]:
        """What a checkpoint holds (:data:`CHECKPOINT_FIELDS`), tensors and plain values."""
        state: dict[str, Any] = {"format": CHECKPOINT_FORMAT}
        state.update({key: codec.save(getattr(self, key)) for key, codec in _INIT_FIELDS.items()})
        for key, (attribute, codec) in CHECKPOINT_FIELDS.items():
            state[key] = codec.save(getattr(self, attribute))
        return state

    def save_checkpoint(self, directory: str | Path) -> Path:
        """Write ``directory/checkpoint.pt`` safely; the one before becomes ``checkpoint.prev.pt``.

        The new checkpoint is written to a temporary file of its own, flushed to disk and
        renamed over ``checkpoint.pt`` after the previous one was renamed to
        ``checkpoint.prev.pt``: a crash at any point leaves a complete checkpoint behind,
        which :meth:`load_checkpoint` finds.
        """
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / CHECKPOINT_FILE
        fd, tmp_name = tempfile.mkstemp(prefix=".checkpoint.", suffix=".tmp", dir=directory)
        try:
            with os.fdopen(fd, "wb") as f:
                torch.save(self.state_dict(), f)
                f.flush()
                os.fsync(f.fileno())
            if path.is_file():
                os.replace(path, directory / PREVIOUS_CHECKPOINT_FILE)
            os.replace(tmp_name, path)
        except BaseException:
            Path(tmp_name).unlink(missing_ok=True)
            raise
        _fsync_dir(directory)
        return path

    @classmethod
    def load_checkpoint(
        cls,
        directory: str | Path,
        demos: Demonstrations | None = None,
        report: Callable[[str], None] | None = None,
        device: torch.device | str = "cpu",
    ) -> DQNTrainer:
        """Rebuild a trainer from ``directory/checkpoint.pt``; it continues bit for bit.

        A missing or damaged ``checkpoint.pt`` falls back to ``checkpoint.prev.pt``, saying
        so through ``report`` (default: a line on stderr); :class:`CheckpointError` when
        neither can be read. The checkpoint is read onto the host whatever device wrote
        it, and the trainer continues on ``device``.
        """
        directory = Path(directory)
        latest, previous = directory / CHECKPOINT_FILE, directory / PREVIOUS_CHECKPOINT_FILE
        if not latest.is_file() and not previous.is_file():
            raise FileNotFoundError(f"no checkpoint at {latest}")
        problems = []
        for path in (latest, previous):
            if not path.is_file():
                problems.append(f"{path.name} is missing")
                continue
            try:
                state = _read_checkpoint(path)
            except CheckpointError as exc:
                problems.append(str(exc))
                continue
            if path == previous:
                say = report or (lambda text: print(text, file=sys.stderr))
                say(f"{problems[0]}; resuming from the previous checkpoint {path}")
            return cls._from_state(state, demos, device)
        raise CheckpointError(f"no readable checkpoint in {directory}: " + "; ".join(problems))

    @classmethod
    def _from_state(
        cls, state: dict[str, Any], demos: Demonstrations | None, device: torch.device | str
    ) -> DQNTrainer:
        args = {key: codec.load(None, state[key]) for key, codec in _INIT_FIELDS.items()}
        trainer = cls(**args, demos=demos, device=device)
        for key, (attribute, codec) in CHECKPOINT_FIELDS.items():
            setattr(trainer, attribute, codec.load(getattr(trainer, attribute), state[key]))
        return trainer


# ------------------------------------------------------------ checkpoint layout


class _Codec(NamedTuple):
    """How one attribute is stored: ``save(value) -> stored``, ``load(value, stored) ->
    value`` (``value`` is the fresh trainer's, for state restored in place)."""

    save: Callable[[Any], Any]
    load: Callable[[Any, Any], Any]


def _load_tensors_into(params: Params, saved: list[torch.Tensor]) -> Params:
    # In place: the optimizer holds these tensors.
    with torch.no_grad():
        for p, s in zip(params, saved, strict=True):
            p.copy_(s)
    return params


def _load_state_into(obj: Any, saved: dict[str, Any]) -> Any:
    obj.load_state_dict(saved)
    return obj


def _load_rng_states(gens: list[np.random.Generator], saved: list[Any]) -> Any:
    for gen, rng_state in zip(gens, saved, strict=True):
        gen.bit_generator.state = rng_state
    return gens


def _save_env(env: PoweredDescentVectorEnv) -> dict[str, Any]:
    return {
        k: (v if k == "rng_states" else torch.from_numpy(np.ascontiguousarray(v)))
        for k, v in env.get_state().items()
    }


def _load_env(env: PoweredDescentVectorEnv, saved: dict[str, Any]) -> PoweredDescentVectorEnv:
    env.set_state({k: (v if k == "rng_states" else v.numpy()) for k, v in saved.items()})
    return env


_VALUE = _Codec(lambda v: v, lambda _, s: s)
_LIST = _Codec(lambda v: v, lambda _, s: list(s))
_STATE_DICT = _Codec(lambda obj: obj.state_dict(), _load_state_into)
_RNGS = _Codec(lambda gens: [g.bit_generator.state for g in gens], _load_rng_states)

#: The constructor's arguments in a checkpoint, by parameter name: the trainer is rebuilt
#: from them before the rest is loaded.
_INIT_FIELDS: dict[str, _Codec] = {
    "config": _Codec(lambda c: c.to_dict(), lambda _, s: DQNConfig.from_dict(s)),
    "env_config": _Codec(lambda c: c.to_dict(), lambda _, s: stored_env(s)),
    "seeds": _VALUE,
    "n_episodes": _VALUE,
}
#: The rest of a checkpoint, declared once for saving and loading: key -> (attribute,
#: codec). The keys are those of format 1; a new key needs a new CHECKPOINT_FORMAT.
CHECKPOINT_FIELDS: dict[str, tuple[str, _Codec]] = {
    "params": ("params", _Codec(lambda ps: [p.detach().clone() for p in ps], _load_tensors_into)),
    "target": (
        "target",
        _Codec(
            lambda ts: ts,
            lambda old, s: [t.to(o.device, copy=True) for o, t in zip(old, s, strict=True)],
        ),
    ),
    "optimizer": ("_rmsprop", _STATE_DICT),  # torch's RMSprop state_dict
    "memory": ("memory", _STATE_DICT),
    "global_step": ("global_step", _VALUE),
    "episode_count": ("episode_count", _LIST),
    "active": ("active", _LIST),
    "diverged": (
        "diverged",
        _Codec(
            lambda d: [[s, e] for s, e in d.items()],
            lambda _, s: {int(seed): int(episode) for seed, episode in s},
        ),
    ),
    "loss_sum": ("_loss_sum", _LIST),
    "updates": ("_updates", _LIST),
    "explore_rngs": ("explore_rngs", _RNGS),
    "sample_rngs": ("sample_rngs", _RNGS),
    "env": ("env", _Codec(_save_env, _load_env)),
    "obs": ("obs", _Codec(lambda o: torch.from_numpy(o.copy()), lambda _, s: s.numpy().copy())),
    "rows": ("rows", _LIST),
}
_STATE_KEYS = frozenset({"format", *_INIT_FIELDS, *CHECKPOINT_FIELDS})


def _read_checkpoint(path: Path) -> dict[str, Any]:
    """A checkpoint's state, or :class:`CheckpointError` naming the file."""
    try:
        # Onto the host: a checkpoint written on a GPU reads on a machine without one.
        state = torch.load(path, weights_only=True, map_location="cpu")
    except Exception as exc:  # a damaged file fails in zip, pickle or tensor reading
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise CheckpointError(f"{path} is damaged ({first})") from None
    if not isinstance(state, dict) or state.get("format") != CHECKPOINT_FORMAT:
        found = state.get("format") if isinstance(state, dict) else type(state).__name__
        raise CheckpointError(f"{path}: unsupported checkpoint format {found!r}")
    missing = sorted(_STATE_KEYS - set(state))
    if missing:
        raise CheckpointError(f"{path} is damaged (missing {missing})")
    return state


def _fsync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def curve_frame(rows: list[dict[str, Any]]) -> pd.DataFrame:
    """The learning curves as a DataFrame sorted by seed and episode."""
    frame = pd.DataFrame(rows)
    if frame.empty:
        return frame
    return frame.sort_values(["seed", "episode"], kind="stable").reset_index(drop=True)


def train(
    config: DQNConfig,
    env_config: EnvConfig,
    seeds: Sequence[int],
    n_episodes: int,
    demos: Demonstrations | None = None,
    threads: int | None = 1,
) -> TrainResult:
    """Train ``len(seeds)`` seeds of one configuration; pure apart from its result."""
    if threads is not None:
        torch.set_num_threads(threads)
    trainer = DQNTrainer(config, env_config, seeds, n_episodes, demos)
    trainer.run()
    return trainer.result()


__all__ = [
    "CHECKPOINT_FIELDS",
    "CheckpointError",
    "DQNTrainer",
    "SeedStreams",
    "TrainResult",
    "curve_frame",
    "seed_streams",
    "train",
]
