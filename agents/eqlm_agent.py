"""Algorithm 3: greedy agents whose output layer learns online with EQLM, many at once.

A agents (e.g. the cells of the 512-agent grid) run in one vector env. Each has frozen
hidden layers and a frozen target network (from a pretrained DQN), its own output layer
beta and P = A^+ (float64, or float32 on request), and its own random stream (the update
seed). Every n_step environment steps each agent updates with its n_step newest transitions
plus k_agent transitions from its agent/demonstration memory and k_random from a
random-policy memory. The environments and the memories stay numpy on the host; with
``device`` the networks, beta and P live on an accelerator (on the CPU they are numpy
arrays, as the stored grids were computed).
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Literal

import numpy as np
import pandas as pd
import torch
from pydantic import model_validator

from agents.config import AgentConfig, AgentConfigError
from agents.eqlm import (
    LowRankP,
    UpdateReport,
    eqlm_update,
    eqlm_update_low_rank,
    init_regularised,
    init_thesis_low_rank,
)
from agents.evaluate import finish_by_guidance
from agents.kernels import linear_tanh
from agents.qnet import Params, forward
from lander.config import EnvConfig
from lander.configmodel import Count, Fraction, NonNegativeInt, Positive, require
from lander.core import TERMINAL_KEYS
from lander.vector import PoweredDescentVectorEnv
from lander.vocabulary import ISOLATED_AGENTS_SCHEME, SCHEME, derive_seed


class EQLMConfig(AgentConfig):
    """Hyperparameters of an EQLM agent (Algorithm 3)."""

    config_label = "EQLM"

    n_step: Count = 4
    """Environment steps between updates."""
    k_agent: NonNegativeInt = 18
    """Transitions per update from the agent/demonstration memory."""
    k_random: NonNegativeInt = 18
    """Transitions per update from the random-policy memory."""
    gamma: Fraction = 0.926
    init: Literal["regularised", "thesis"] = "regularised"
    """``regularised`` (Eq. 2.32) or ``thesis`` (Eq. 6.5)."""
    gamma_bar: Positive = 1e-3
    n_init: Count = 1000
    """Transitions per source (pretrained, random, demonstration) in the init batch."""
    precision: Literal["float64", "float32"] = "float64"
    """dtype of P = A^+. ``float32`` halves the memory traffic that bounds the update;
    beta, the gain and the residual stay float64. Its drift against float64 over a grid
    cell is measured in benchmarks/eqlm_float32_drift.py (BENCHMARKS.md)."""
    device: Literal["cpu", "cuda", "mps"] = "cpu"
    """Where the networks, beta and P live; the environments and memories stay on the
    host. ``mps`` has no float64, so there everything is float32."""

    @model_validator(mode="after")
    def _consistent(self) -> EQLMConfig:
        require(
            self.precision == "float64" or self.init == "regularised",
            "precision",
            self.precision,
            "'float64' with init = 'thesis' (its P is not symmetric; float32 keeps only "
            "the symmetric downdate)",
        )
        require(
            self.device != "mps" or self.precision == "float32",
            "device",
            self.device,
            "'cpu' or 'cuda' with precision = 'float64' ('mps' has no float64: set "
            "precision = 'float32')",
        )
        return self


def available_devices() -> list[str]:
    """The values of ``EQLMConfig.device`` this machine can run."""
    found = ["cpu"]
    if torch.cuda.is_available():
        found.append("cuda")
    if torch.backends.mps.is_available():
        found.append("mps")
    return found


def check_device(device: str) -> None:
    """Raise a one-line :class:`AgentConfigError` unless ``device`` is available here."""
    here = available_devices()
    if device not in here:
        raise AgentConfigError(
            f"device = {device!r} is not available on this machine; available: "
            + ", ".join(repr(d) for d in here)
        )


@dataclass
class Memory:
    """Fixed transitions (obs, action, reward, next_obs, done) shared by the agents."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    done: np.ndarray

    def take(self, index: np.ndarray) -> tuple[np.ndarray, ...]:
        return (
            self.obs[index],
            self.action[index],
            self.reward[index],
            self.next_obs[index],
            self.done[index],
        )

    def __len__(self) -> int:
        return int(self.obs.shape[0])


CACHE_CHUNK = 512
"""Rows of a memory whose features one pass computes (:class:`MemoryFeatures`)."""


class MemoryFeatures:
    """The frozen networks' outputs for the rows of a fixed memory, each row computed once.

    An EQLM agent's hidden layers and target network never change, nor do its memories, so
    a sampled row's features (the last hidden layer) and its target value
    (``max_a Q_target(s', a)``) are the same at every update. They are computed for a whole
    chunk of :data:`CACHE_CHUNK` consecutive rows the first time one of its rows is drawn,
    and kept: a row's numbers then depend only on the network and its chunk, not on which
    agent drew it, when, or with which batch-mates. Agents with the same networks (the cells
    of one pretraining run) share one cache. On the host only (float32, as computed).
    """

    def __init__(self, memory: Memory, hidden: Params, target: Params) -> None:
        self.memory = memory
        self.hidden = hidden  # one network: each tensor (1, ...)
        self.target = target
        n = len(memory)
        self.h = np.empty((n, hidden[-1].shape[-1]), np.float32)
        self.q = np.empty(n, np.float32)
        self.ready = np.zeros(-(-n // CACHE_CHUNK), dtype=bool)

    def take(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(features, target values) of the rows ``index`` (any shape), computing the chunks
        not computed yet."""
        for c in np.unique(index // CACHE_CHUNK):
            if not self.ready[c]:
                self._compute(int(c))
        return self.h[index], self.q[index]

    def _compute(self, chunk: int) -> None:
        rows = slice(chunk * CACHE_CHUNK, min((chunk + 1) * CACHE_CHUNK, len(self.memory)))
        obs = torch.from_numpy(np.ascontiguousarray(self.memory.obs[rows], np.float32))[None]
        nxt = torch.from_numpy(np.ascontiguousarray(self.memory.next_obs[rows], np.float32))
        with torch.no_grad():
            self.h[rows] = _last_hidden(self.hidden, obs)[0].numpy()
            self.q[rows] = forward(self.target, nxt[None]).amax(dim=2)[0].numpy()
        self.ready[chunk] = True


def network_groups(hidden: Params, target: Params) -> list[int]:
    """For each agent of a batch, the index of the first agent whose hidden layers and
    target network are exactly its own."""
    first: list[int] = []
    for i in range(hidden[0].shape[0]):
        same = next(
            (
                j
                for j in sorted(set(first))
                if all(torch.equal(p[i], p[j]) for p in (*hidden, *target))
            ),
            i,
        )
        first.append(same)
    return first


def random_memory(n: int, seed: int, observation: str = "raw") -> Memory:
    """``n`` transitions of a uniformly random policy in the chapter-6 environment."""
    env = PoweredDescentVectorEnv(16, scenario="disturbed", observation=observation)
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    parts: list[tuple[np.ndarray, ...]] = []
    while sum(len(p[0]) for p in parts) < n:
        a = rng.integers(env.actions.n, size=16)
        nxt, r, term, _, info = env.step(a)
        parts.append((obs, a, r, info["final_obs"], term.astype(np.float64)))
        obs = nxt
    cat = [np.concatenate([p[j] for p in parts])[:n] for j in range(5)]
    return Memory(*cat)


def combined_memory(*memories: Memory) -> Memory:
    """One memory of the transitions of ``memories``, in that order (§6.3.2's
    D_agent/demo: the agent's own transitions, then the demonstrations)."""
    return Memory(*(np.concatenate([getattr(m, f.name) for m in memories]) for f in fields(Memory)))


def split_network(params: Params) -> tuple[Params, np.ndarray]:
    """Hidden layers (frozen, on the host) and the output layer as beta (A, N3 + 1, m),
    bias last."""
    hidden = [p.detach().cpu() for p in params[:-2]]
    w, b = (p.detach().cpu().double().numpy() for p in params[-2:])
    return hidden, np.concatenate([w, b], axis=1)


def _last_hidden(hidden: Params, obs: torch.Tensor) -> torch.Tensor:
    h = obs
    for layer in range(len(hidden) // 2):
        h = linear_tanh(h, hidden[2 * layer], hidden[2 * layer + 1])
    return h


def features(hidden: Params, obs: torch.Tensor) -> np.ndarray:
    """Last hidden layer's outputs with the constant 1 appended: (A, n, N3 + 1) float64."""
    out = _last_hidden(hidden, obs).double().numpy()
    return np.concatenate([out, np.ones((*out.shape[:2], 1))], axis=2)


@dataclass
class EQLMAgents:
    """A batch of EQLM agents (see the module docstring)."""

    hidden: Params
    target: Params
    beta: Any
    """(A, N, m) float64: a numpy array on the CPU, else a tensor on the device."""
    P: Any
    """(A, N, N) in ``config.precision``: numpy on the CPU, else a tensor on the device;
    with ``init = "thesis"`` on the CPU its factors, a :class:`agents.eqlm.LowRankP`."""
    config: EQLMConfig
    agent_memory: Memory
    """The memory the online updates draw their ``k_agent`` samples from."""
    random_memory: Memory
    rngs: list[np.random.Generator]
    symmetric: bool = True
    failed: dict[int, str] = field(default_factory=dict)
    _groups: list[int] | None = field(default=None, repr=False)
    _caches: dict[tuple[int, int], MemoryFeatures] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        check_device(self.config.device)

    @classmethod
    def from_pretrained(
        cls,
        params: Params,
        target: Params,
        config: EQLMConfig,
        agent_memory: Memory,
        random_memory: Memory,
        demo_memory: Memory,
        init_seeds: list[int],
        update_seeds: list[int],
        update_memory: Memory | None = None,
    ) -> EQLMAgents:
        """Initialise A agents from A pretrained networks (batched like the DQN's).

        The initialisation batch draws from ``agent_memory``, ``random_memory`` and
        ``demo_memory`` alike (§6.2.2); the online updates draw their ``k_agent`` samples
        from ``update_memory`` (None: ``agent_memory``), which §6.3.2 makes the agent's
        memory and the demonstrations together (:func:`combined_memory`)."""
        hidden, beta0 = split_network(params)
        target = [p.detach().cpu() for p in target]  # the init batch is built on the host
        agents = cls(
            hidden,
            target,
            beta0,
            np.zeros(0),
            config,
            agent_memory,
            random_memory,
            [np.random.default_rng([s, 1]) for s in update_seeds],
            symmetric=config.init == "regularised",
        )
        h_rows, t_rows = [], []
        for i, seed in enumerate(init_seeds):  # Eq. 6.5 / 2.32 batch: 3 x n_init transitions
            rng = np.random.default_rng([seed, 0])
            parts = [
                m.take(rng.integers(0, len(m), config.n_init))
                for m in (agent_memory, random_memory, demo_memory)
            ]
            batch = tuple(np.concatenate([p[j] for p in parts]) for j in range(5))
            h, t = agents.targets_for(batch, agent=i)
            h_rows.append(h)
            t_rows.append(t)
        H, T = np.stack(h_rows), np.stack(t_rows)
        if config.init == "regularised":
            P, agents.beta = init_regularised(H, T, config.gamma_bar)
            agents.P = np.ascontiguousarray(P)
        else:  # rank m: kept as its factors (agents.eqlm.LowRankP)
            agents.P = init_thesis_low_rank(beta0, H, T)
        agents.beta = np.ascontiguousarray(agents.beta)
        if update_memory is not None:
            agents.agent_memory = update_memory
        agents.place()
        return agents

    def place(self) -> None:
        """Cast P to the configured precision and move the networks, beta and P to the
        configured device (on the CPU, beta and P stay numpy arrays)."""
        c = self.config
        if not isinstance(self.P, LowRankP):
            self.P = np.ascontiguousarray(
                self.P, np.float32 if c.precision == "float32" else np.float64
            )
        if c.device != "cpu":
            self.to_device(c.device)

    def to_device(self, device: str | torch.device) -> None:
        """The networks, beta and P as tensors on ``device``, which is what a configured
        device other than the CPU does (``"cpu"`` gives CPU tensors: the same code path,
        for checking it without an accelerator)."""
        dev = torch.device(device)
        work = torch.float32 if dev.type == "mps" else torch.float64  # MPS has no float64
        # The factored P's update is the host's; a device takes the general form's N x N P.
        P = torch.as_tensor(self.P.full() if isinstance(self.P, LowRankP) else self.P)
        self.hidden = [p.to(dev) for p in self.hidden]
        self.target = [p.to(dev) for p in self.target]
        self.P = (P.to(work) if P.dtype == torch.float64 else P).to(dev).contiguous()
        self.beta = torch.as_tensor(self.beta).to(work).to(dev).contiguous()

    @property
    def n(self) -> int:
        return int(self.beta.shape[0])

    @property
    def on_host(self) -> bool:
        """Whether beta and P are numpy arrays (the CPU) rather than device tensors."""
        return isinstance(self.beta, np.ndarray)

    def _on_device(self, x: np.ndarray, dtype: torch.dtype | None = None) -> torch.Tensor:
        """A host array as a tensor in ``dtype`` (default beta's) on beta's device."""
        t = torch.from_numpy(np.ascontiguousarray(x))
        return t.to(dtype or self.beta.dtype).to(self.beta.device)

    def _features(self, hidden: Params, obs: np.ndarray) -> Any:
        """:func:`features` of host observations: numpy on the CPU, else a tensor in
        beta's dtype on its device."""
        o = torch.from_numpy(np.ascontiguousarray(obs, np.float32))
        if self.on_host:
            return features(hidden, o)
        h = _last_hidden(hidden, o.to(self.beta.device)).to(self.beta.dtype)
        return torch.cat([h, torch.ones_like(h[..., :1])], dim=2)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q (A, n, m) for observations (A, n, obs_dim), on the host."""
        q = self._features(self.hidden, obs) @ self.beta
        return q if self.on_host else q.cpu().numpy()

    def targets_for(
        self,
        batch: tuple[np.ndarray, ...],
        agent: int | None = None,
        rows: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """(H, T) of thesis §6.2 (docs/agents.md).

        T = Q(s, .) except T[a] = r + gamma max_a Q_target(s', a).

        ``batch`` holds every agent's transitions (A, k, ...), or one agent's (k, ...) with
        ``agent``, or those of the agents ``rows`` (len(rows), k, ...) with ``rows``.
        """
        obs, action, reward, next_obs, done = batch
        sl: Any = slice(None) if agent is None else slice(agent, agent + 1)
        if rows is not None:
            sl = rows if self.on_host else torch.as_tensor(rows, device=self.beta.device)
        hidden = [p[sl] for p in self.hidden]
        if agent is not None:
            obs, next_obs = obs[None], next_obs[None]
            action, reward, done = action[None], reward[None], done[None]
        H = self._features(hidden, obs)
        T = H @ self.beta[sl]
        no = torch.from_numpy(np.ascontiguousarray(next_obs, np.float32))
        with torch.no_grad():
            q = forward([p[sl] for p in self.target], no.to(self.beta.device)).amax(dim=2)
        gamma = self.config.gamma
        if self.on_host:
            y = reward + gamma * (1.0 - done) * q.double().numpy()
            np.put_along_axis(T, action[..., None].astype(np.int64), y[..., None], axis=2)
        else:
            r, d = self._on_device(reward), self._on_device(done)
            y = r + gamma * (1.0 - d) * q.to(T.dtype)
            T.scatter_(2, self._on_device(action, torch.int64)[..., None], y[..., None])
        return (H[0], T[0]) if agent is not None else (H, T)

    def _cached_targets(
        self,
        recent: tuple[np.ndarray, ...],
        draws: list[tuple[Memory, np.ndarray]],
        rows: np.ndarray | None,
    ) -> tuple[Any, Any]:
        """:meth:`targets_for` of the recent transitions followed by the memory rows
        ``draws`` (memory, (A', k) indices), those taken from :class:`MemoryFeatures`."""
        agents = np.arange(self.n) if rows is None else rows
        sl: Any = slice(None) if rows is None else rows
        if not self.on_host and rows is not None:
            sl = torch.as_tensor(rows, device=self.beta.device)
        obs, action, reward, next_obs, done = recent
        dev = self.hidden[0].device
        with torch.no_grad():
            h_recent = _last_hidden([p[sl] for p in self.hidden], _host(obs).to(dev))
            q_next = forward([p[sl] for p in self.target], _host(next_obs).to(dev)).amax(dim=2)
        h_parts, q_parts = [h_recent.cpu().numpy()], [q_next.cpu().numpy()]
        actions, rewards, dones = [action], [reward], [done]
        groups = np.asarray(self._network_groups())[agents]
        for memory, index in draws:
            h = np.empty((len(agents), index.shape[1], h_parts[0].shape[2]), np.float32)
            q = np.empty(index.shape, np.float32)
            for g in np.unique(groups).tolist():
                mine = groups == g
                h[mine], q[mine] = self._memory_features(g, memory).take(index[mine])
            h_parts.append(h)
            q_parts.append(q)
            actions.append(memory.action[index])
            rewards.append(memory.reward[index])
            dones.append(memory.done[index])
        out = np.concatenate(h_parts, axis=1)
        y_parts = (np.concatenate(x, axis=1) for x in (rewards, dones, q_parts))
        r, d, q_all = (np.asarray(x, np.float64) for x in y_parts)
        a = np.concatenate(actions, axis=1).astype(np.int64)
        if self.on_host:
            out64 = out.astype(np.float64)
            H = np.concatenate([out64, np.ones((*out.shape[:2], 1))], axis=2)
            T = H @ self.beta[sl]
            y = r + self.config.gamma * (1.0 - d) * q_all
            np.put_along_axis(T, a[..., None], y[..., None], axis=2)
            return H, T
        h_t = self._on_device(out)
        H_t = torch.cat([h_t, torch.ones_like(h_t[..., :1])], dim=2)
        T_t = H_t @ self.beta[sl]
        rd, dd, qd = (self._on_device(x) for x in (r, d, q_all.astype(np.float32)))
        y_t = rd + self.config.gamma * (1.0 - dd) * qd
        T_t.scatter_(2, self._on_device(a, torch.int64)[..., None], y_t[..., None])
        return H_t, T_t

    def _network_groups(self) -> list[int]:
        if self._groups is None:
            self._groups = network_groups(self.hidden, self.target)
        return self._groups

    def _memory_features(self, group: int, memory: Memory) -> MemoryFeatures:
        key = (group, id(memory))
        if key not in self._caches:
            one = slice(group, group + 1)
            self._caches[key] = MemoryFeatures(
                memory,
                [p[one].detach().cpu() for p in self.hidden],
                [p[one].detach().cpu() for p in self.target],
            )
        return self._caches[key]

    def update(self, recent: tuple[np.ndarray, ...], active: np.ndarray | None = None) -> None:
        """One EQLM step: recent (A, n_step, ...) + sampled memories.

        ``active`` (A booleans; None: all) picks the agents that update. The others are
        left as they are and draw nothing from their random streams, so that an agent
        that has flown its episodes is not changed by batch-mates that fly on.
        """
        c = self.config
        rows = None if active is None or active.all() else np.flatnonzero(active)
        if rows is not None and rows.size == 0:
            return
        if rows is not None:
            recent = tuple(r[rows] for r in recent)
        rngs = self.rngs if rows is None else [self.rngs[i] for i in rows]
        draws = []
        for memory, k in ((self.agent_memory, c.k_agent), (self.random_memory, c.k_random)):
            if k > 0:
                draws.append((memory, np.stack([rng.integers(0, len(memory), k) for rng in rngs])))
        H, T = self._cached_targets(recent, draws, rows)
        report = UpdateReport({})
        if isinstance(self.P, LowRankP):
            if rows is None:
                eqlm_update_low_rank(self.P, self.beta, H, T, report)
            else:
                P, beta = self.P[rows], np.ascontiguousarray(self.beta[rows])
                eqlm_update_low_rank(P, beta, H, T, report)
                self.P[rows], self.beta[rows] = P, beta
            self.failed.update(
                {int(i if rows is None else rows[i]): why for i, why in report.failed.items()}
            )
            return
        if rows is None:
            self.P, self.beta = eqlm_update(
                self.P, self.beta, H, T, self.symmetric, report, inplace=True
            )
            self.failed.update(report.failed)
            return
        at: Any = rows if self.on_host else torch.as_tensor(rows, device=self.beta.device)
        P, beta = eqlm_update(
            _contiguous(self.P[at]),
            _contiguous(self.beta[at]),
            H,
            T,
            self.symmetric,
            report,
            inplace=True,
        )
        self.P[at], self.beta[at] = P, beta
        self.failed.update({int(rows[i]): why for i, why in report.failed.items()})


def _host(obs: np.ndarray) -> torch.Tensor:
    """Host observations as the float32 tensor the networks read."""
    return torch.from_numpy(np.ascontiguousarray(obs, np.float32))


def _contiguous(x: Any) -> Any:
    return np.ascontiguousarray(x) if isinstance(x, np.ndarray) else x.contiguous()


def run_online(
    agents: EQLMAgents,
    env_config: EnvConfig,
    n_episodes: int,
    env_seeds: list[int],
    learn: bool = True,
    terminal_descent: bool = False,
    scheme: int = SCHEME,
) -> pd.DataFrame:
    """Each agent flies ``n_episodes`` greedy episodes, updating online if ``learn``.

    With ``terminal_descent`` (the env needs ``handover_altitude_m``) the optimiser flies
    the last metres of every episode that reaches the hand-over altitude (§6.3.3), its
    disturbances drawn with :func:`landing_seed` under ``scheme`` (a stored study's
    scheme, ``lander.vocabulary.stored_scheme``; new studies: the current one). From
    scheme 3 an agent that has flown its episodes stops updating while its batch-mates
    fly on.

    Returns one row per agent and episode with the terminal statistics.
    """
    if terminal_descent and env_config.handover_altitude_m is None:
        raise ValueError("terminal_descent needs an env with handover_altitude_m (e.g. 10.0)")
    a = agents.n
    env = PoweredDescentVectorEnv(a, config=env_config)
    obs, _ = env.reset(seed=env_seeds)
    done_count = np.zeros(a, dtype=np.int64)
    buffer: list[tuple[np.ndarray, ...]] = []
    rows: list[dict[str, Any]] = []
    while (done_count < n_episodes).any():
        q = agents.q_values(obs[:, None, :])[:, 0]
        actions = q.argmax(axis=1)
        nxt, reward, terminated, _, info = env.step(actions)
        buffer.append((obs, actions, reward, info["final_obs"], terminated.astype(np.float64)))
        obs = nxt
        if learn and len(buffer) == agents.config.n_step:
            recent = tuple(np.stack([b[j] for b in buffer], axis=1) for j in range(5))
            # Only agents still flying their episodes learn: one that is done waits
            # unchanged for its batch-mates, as if it had flown alone (stored grids of an
            # earlier scheme kept every agent learning until the batch ended).
            isolated = scheme >= ISOLATED_AGENTS_SCHEME
            agents.update(recent, active=done_count < n_episodes if isolated else None)
        if len(buffer) == agents.config.n_step:
            buffer = []
        for i in np.flatnonzero(info["_terminal"]).tolist():
            if done_count[i] < n_episodes:
                done_count[i] += 1
                row = {k: info["terminal"][k][i].item() for k in TERMINAL_KEYS}
                if terminal_descent and not row["truncated"] and info["position"][i, 2] > 0:
                    row.update(
                        finish_by_guidance(
                            info,
                            i,
                            env_config,
                            landing_seed(env_seeds[i], int(done_count[i]), scheme),
                            row,
                        )
                    )
                rows.append({"agent": i, "episode": int(done_count[i]), **row})
    return pd.DataFrame(rows).sort_values(["agent", "episode"]).reset_index(drop=True)


def landing_seed(env_seed: int, episode: int, scheme: int = SCHEME) -> int:
    """The seed of the optimiser's landing in episode ``episode`` of an online agent.

    Scheme 1 (studies stored before seeds were derived) used ``env_seed * 100_003 +
    episode``; later schemes derive it through ``SeedSequence``.
    """
    if scheme == 1:
        return env_seed * 100_003 + episode
    return derive_seed("online-landing", env_seed, episode)


def agent_test_tables(frame: pd.DataFrame) -> dict[int, pd.DataFrame]:
    """The Table 4.4-format test table of each agent of a :func:`run_online` frame."""
    from lander.stats import terminal_table

    return {int(str(a)): terminal_table(g) for a, g in frame.groupby("agent")}


__all__ = [
    "EQLMAgents",
    "EQLMConfig",
    "Memory",
    "agent_test_tables",
    "available_devices",
    "check_device",
    "combined_memory",
    "features",
    "landing_seed",
    "random_memory",
    "run_online",
    "split_network",
]
