"""The test flights of Tables 6.4-6.8: units of the study engine, stored as MLflow runs.

The flights start from the agent carried on from Table 6.3, rebuilt from its grid seeds
(its initialisation draw, its update stream and its online training episodes replayed;
an agent's numbers do not depend on its batch-mates, so the rebuilt agent is the grid's).
Each flight is a plain function run as one Ray task; its test episodes are stored as a run
of the grid's experiment (tag ``lander.kind = reproduce``, ``lander.reproduce`` = the
flight's key, artifact ``test_episodes.parquet``), and a rerun reads every stored flight
back instead of flying it again.

- :class:`FlightsKind`: any set of flights (Tables 6.4, 6.5).
- :class:`ChangedFlightsKind`: the changed-environment kind
  (:class:`studies.changed_env.ChangedEnvKind`) with its units stored, forking the carried
  agent into the kind's update seeds (Tables 6.7, 6.8).
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from lander.vocabulary import SCHEME, TAG_KIND, TEST_FILE, derive_seed
from studies.changed_env import ChangedEnvKind
from studies.eqlm_grid import GridSpec
from studies.kind import Outcome, Progress, Unit, UnitKind
from studies.kinds.eqlm_seeds import AgentSeeds
from studies.run_context import run_tags

if TYPE_CHECKING:
    from studies.engine.context import Context

RUN_REPRODUCE = "reproduce"
"""The ``lander.kind`` of a stored test flight."""
TAG_FLIGHT = "lander.reproduce"
"""Which flight a stored run holds (``6.4/eqlm/p0-i1-s9`` and so on)."""
HANDOVER_M = 10.0
"""§6.3.3: the optimiser flies the last 10 m."""
FRESH = 1
"""Last entry of the seed path of the fresh test episodes (see :func:`fresh_seed`)."""


def fresh_seed(*path: int) -> int:
    """Seeds of the flights these tables add to the grid, apart from every grid stream.

    Paths: (pretrain, init, seed, 1) the fresh test episodes of Tables 6.4-6.5 (the
    pretrained and the EQLM agent fly the same ones); (initial state, 2) the open-loop
    flights of 6.5; (chunk, 3) those of 6.8. The grid's own test episodes use 3-entry
    paths of the same purpose, so none of these coincides with them.
    """
    return derive_seed("eqlm-test-env", *path)


# ------------------------------------------------------------------ units (Ray tasks)


def _agent(
    grid: dict[str, Any], uri: str, run_id: str, replay: int, cell: AgentSeeds, scheme: int
) -> Any:
    """The grid's agent of ``cell`` after its online training episodes, and its env, under
    the grid's ``scheme``."""
    import torch
    from mlflow.tracking import MlflowClient

    from agents.eqlm_agent import run_online
    from studies.kinds.eqlm_tasks import build_agents

    g = GridSpec.model_validate(grid)
    torch.set_num_threads(g.threads_per_task)
    agents, env = build_agents(g, MlflowClient(uri), run_id, replay, [cell], scheme=scheme)
    run_online(agents, env, g.eqlm_episodes, [cell.train_env], scheme=scheme)
    return agents, env


def fly_chosen(
    grid: dict[str, Any],
    uri: str,
    run_id: str,
    replay: int,
    cell: AgentSeeds,
    test_seed: int,
    episodes: int,
    descent: bool,
    scheme: int = SCHEME,
) -> pd.DataFrame:
    """The chosen agent rebuilt, then ``episodes`` test episodes with online updates
    (with ``descent``, the optimiser flies the last 10 m of each), under the grid's
    ``scheme``."""
    from agents.eqlm_agent import run_online

    agents, env = _agent(grid, uri, run_id, replay, cell, scheme)
    if descent:
        env = env.replace(handover_altitude_m=HANDOVER_M)
    return run_online(agents, env, episodes, [test_seed], terminal_descent=descent, scheme=scheme)


def fly_pretrained(uri: str, run_ids: list[str], test_seed: int, episodes: int) -> pd.DataFrame:
    """The pretrained networks ``run_ids`` with fixed weights, each flying the same
    ``episodes`` test episodes (``agent`` = the index in ``run_ids``)."""
    import torch
    from mlflow.tracking import MlflowClient

    from agents.eqlm_agent import EQLMAgents, EQLMConfig, Memory, run_online, split_network
    from lander.config import stored_env
    from studies.kinds.eqlm_tasks import load_pretrained

    torch.set_num_threads(1)
    client = MlflowClient(uri)
    states = [load_pretrained(client, r) for r in run_ids]
    params = [
        torch.stack([s["params"][j] for s in states]) for j in range(len(states[0]["params"]))
    ]
    target = [
        torch.stack([s["target"][j] for s in states]) for j in range(len(states[0]["target"]))
    ]
    hidden, beta = split_network(params)
    none = Memory(*(np.zeros(0) for _ in range(5)))
    agents = EQLMAgents(hidden, target, beta, np.zeros(0), EQLMConfig(), none, none, [])
    env = stored_env(states[0]["env"])
    return run_online(agents, env, episodes, [test_seed] * len(run_ids), learn=False)


def fly_open_loop(env: dict[str, Any], episodes: int, seed: int) -> pd.DataFrame:
    """Full open-loop optimal flights with the env's disturbances (Tables 6.5, 6.8)."""
    from lander.config import stored_env
    from lander.guidance.terminal import open_loop_baseline

    return open_loop_baseline(episodes, stored_env(env), seed=seed)


def fly_changed(
    grid: dict[str, Any],
    uri: str,
    run_id: str,
    replay: int,
    cell: AgentSeeds,
    forks: list[AgentSeeds],
    changed: dict[str, Any],
    n_ep: int,
    episodes: int,
    descent: bool,
    scheme: int = SCHEME,
) -> pd.DataFrame:
    """The chosen agent, forked into one agent per entry of ``forks`` (its update stream),
    trained online for ``n_ep`` episodes of the changed environment (0: not at all, and
    tested without updates, the offline-updated agent), then tested there."""
    from agents.eqlm import repeat_agents
    from agents.eqlm_agent import EQLMAgents, run_online

    agents, env = _agent(grid, uri, run_id, replay, cell, scheme)
    n = len(forks)
    fork = EQLMAgents(
        [p.repeat(n, *([1] * (p.dim() - 1))) for p in agents.hidden],
        [p.repeat(n, *([1] * (p.dim() - 1))) for p in agents.target],
        np.ascontiguousarray(np.repeat(agents.beta, n, axis=0)),
        repeat_agents(agents.P, n),
        agents.config,
        agents.agent_memory,
        agents.random_memory,
        [np.random.default_rng([s.update, 1]) for s in forks],
        agents.symmetric,
    )
    # With the descent, only the test episodes hand over at 10 m: the agents it tests are
    # those of the table without it (Table 6.8 tests Table 6.7's online agents).
    test_env = env.replace(**changed)
    if n_ep > 0:
        train_env = test_env.replace(handover_altitude_m=None)
        run_online(fork, train_env, n_ep, [s.train_env for s in forks], scheme=scheme)
    tests = [s.test_env for s in forks]
    return run_online(
        fork, test_env, episodes, tests, learn=n_ep > 0, terminal_descent=descent, scheme=scheme
    )


# ------------------------------------------------------------- stored flights (kinds)

Flight = tuple[Callable[..., pd.DataFrame], tuple[Any, ...]]


class _StoredFlights:
    """Flights kept as runs of the experiment, read back by their key."""

    ctx: Context
    experiment_id: str
    flights: dict[str, Flight]
    frames: dict[str, pd.DataFrame]
    launched: bool

    def _load(self) -> None:
        from mlflow.tracking import MlflowClient

        client: MlflowClient = self.ctx.client
        query = f"tags.`{TAG_KIND}` = '{RUN_REPRODUCE}'"
        for run in client.search_runs([self.experiment_id], query, max_results=50_000):
            key = run.data.tags.get(TAG_FLIGHT)
            if run.info.status != "FINISHED" or key not in self.flights or key in self.frames:
                continue
            with tempfile.TemporaryDirectory() as tmp:
                path = client.download_artifacts(run.info.run_id, TEST_FILE, tmp)
                self.frames[key] = pd.read_parquet(path)

    def _record(self, key: str, frame: pd.DataFrame) -> None:
        client = self.ctx.client
        run = client.create_run(
            self.experiment_id,
            run_name=key,
            tags={**run_tags(), TAG_KIND: RUN_REPRODUCE, TAG_FLIGHT: key},
        )
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / TEST_FILE
            frame.to_parquet(path)
            client.log_artifact(run.info.run_id, str(path))
            self.frames[key] = pd.read_parquet(path)  # what a rerun reads back
        client.set_terminated(run.info.run_id, "FINISHED")

    # The loop both flight kinds share: every stored flight once, in one batch of units.

    def nothing_to_run(self) -> bool:
        return set(self.flights) <= set(self.frames)

    def next_units(self) -> list[Unit]:
        if self.launched:
            return []
        self.launched = True
        return self._units()

    def on_done(self, unit: Unit, outcome: Outcome) -> None:
        if outcome.error is not None:
            raise outcome.error
        self._record(str(unit.trials[0]), outcome.value)

    def progress(self) -> Progress:
        return Progress("flights", len(self.frames), len(self.flights), "flight", "test flights")

    def _units(self) -> list[Unit]:
        return [
            Unit(fn, args, (key,))
            for key, (fn, args) in self.flights.items()
            if key not in self.frames
        ]


class FlightsKind(_StoredFlights, UnitKind):
    """Test flights of the chosen agent (Tables 6.4, 6.5), stored in the grid's experiment."""

    tag = "eqlm-grid"

    def __init__(self, name: str, flights: dict[str, Flight]) -> None:
        self.name = name
        self.flights = flights
        self.frames = {}
        self.launched = False

    def open(self, ctx: Context) -> None:
        self.ctx = ctx
        self.experiment_id = ctx.experiment().id
        self._load()

    def summary(self) -> dict[str, pd.DataFrame]:
        return self.frames


class ChangedFlightsKind(_StoredFlights, ChangedEnvKind):
    """The changed-environment kind with its flights stored, starting from the chosen
    agent (cell ``seed`` of the pair) rather than from the pair's fresh initialisation."""

    writes = True

    def __init__(
        self,
        grid: GridSpec,
        cell: tuple[int, int, int],
        table: str,
        seeds: int,
        exponent: int,
        test_episodes: int,
        open_loop: int = 0,
    ) -> None:
        """Agent ``cell`` (pretrain, init, seed) of ``grid``, forked into ``seeds`` update
        seeds, for ``table``: ``6.7`` (offline, and online for N_ep = 2^``exponent``) or
        ``6.8`` (online with the 10 m descent, and ``open_loop`` open-loop flights)."""
        p, i, self.cell_seed = cell
        descent = table == "6.8"
        super().__init__(grid, p, i, range(exponent, exponent + 1), seeds, test_episodes, descent)
        self.table, self.open_loop = table, open_loop
        self.flights = {}
        self.frames = {}

    def open(self, ctx: Context) -> None:
        super().open(ctx)  # the grid's pretraining run and seed scheme; refuses a missing grid
        experiment = ctx.existing_experiment()
        assert experiment is not None
        self.experiment_id = experiment.id
        from lander.config import SCENARIOS

        p, i, s = self.pretrain, self.init, self.cell_seed
        changed = dict(SCENARIOS["changed"])
        if self.terminal_descent:
            changed["handover_altitude_m"] = HANDOVER_M
        cell = self.seeds.cell(p, i, s)
        args = (self.grid.model_dump(), ctx.tracking_uri, self.run_id, self.seeds.replay_sample(p))
        where = f"p{p}-i{i}-s{s}"
        # As the kind's own plan: the offline baseline (6.7 only), then one unit per N_ep.
        plan = [(0, 0)] if not self.terminal_descent else []
        for n_ep, e in plan + [(2**e, e) for e in self.exponents]:
            forks = [self.seeds.changed(p, i, k, e) for k in range(self.n_seeds)]
            mode = f"online-{n_ep}" if n_ep else "offline"
            self.flights[f"{self.table}/{mode}/{where}"] = (
                fly_changed,
                (
                    *args,
                    cell,
                    forks,
                    changed,
                    n_ep,
                    self.test_episodes,
                    self.terminal_descent,
                    self.seeds.scheme,
                ),
            )
        if self.terminal_descent:
            env = pretrained_env(ctx.client, self.run_id)
            loop = {**env, **changed, "handover_altitude_m": None}
            for c, n in enumerate(_chunks(self.open_loop)):
                self.flights[f"{self.table}/open-loop/{c}"] = (
                    fly_open_loop,
                    (loop, n, fresh_seed(c, 3)),
                )
        self._load()

    def summary(self) -> dict[str, pd.DataFrame]:  # type: ignore[override]
        return self.frames


def _chunks(total: int, size: int = 300) -> list[int]:
    """``total`` flights in units of at most ``size``."""
    return [min(size, total - start) for start in range(0, total, size)]


def pretrained_env(client: Any, run_id: str) -> dict[str, Any]:
    """The env a stored pretraining run was trained in (``EnvConfig.to_dict`` form)."""
    from studies.kinds.eqlm_tasks import load_pretrained

    env: dict[str, Any] = load_pretrained(client, run_id)["env"]
    return env


__all__ = [
    "FRESH",
    "HANDOVER_M",
    "RUN_REPRODUCE",
    "TAG_FLIGHT",
    "ChangedFlightsKind",
    "Flight",
    "FlightsKind",
    "fly_changed",
    "fly_chosen",
    "fly_open_loop",
    "fly_pretrained",
    "fresh_seed",
    "pretrained_env",
]
