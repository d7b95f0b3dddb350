"""Table 6.9 (the time of one EQLM update, this host beside the thesis's) and Figure
6.10 (output-weight change, EQLM against RMSprop, compared in words).

Neither trains an agent, so neither runs through the study engine, Ray or MLflow: Table
6.9 is a timing on this host and Figure 6.10 a fixed computation of seconds per run;
both are recomputed on every call. Both use the network of Table 6.1 (300-200-300 tanh
layers, raw state, 27 actions) with Glorot weights: the cost of an update does not
depend on the weights, and the figure compares update rules from one start.
"""

from __future__ import annotations

import contextlib
import functools
import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np

from lander.numerics import cpu_id
from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.eqlm_tables import pretrained_grid
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.table import Claim, FigureComparison, Measured, format_value
from studies.reproduce.thesis import thesis_data

if TYPE_CHECKING:
    from agents.eqlm_agent import EQLMAgents, Memory
    from agents.qnet import Params

SEED = 0
"""Root of the networks' and data streams' seeds: run r draws from ``[SEED, r]``."""
THREADS = 1
"""Torch threads while timing (one core; the machine has two and other work on them)."""
N_INIT = 1000
"""Transitions per source of the EQLM initialisation batch (§6.2.2: 3 x 1000)."""
WARMUP = {"full": 20, "reduced": 20, "smoke": 3}
"""Untimed updates before the timed ones (allocator, caches, lazy initialisation)."""
LEARNING_RATES = (1e-5, 1e-4)
"""RMSprop's two learning rates in Figure 6.10 (§6.3.4)."""
EQLM = "EQLM"
Init = Literal["regularised", "thesis"]
STARTS: dict[str, Init] = {"Eq. 6.5": "thesis", "Eq. 2.32": "regularised"}
"""Figure 6.10's two starts: the thesis's initialisation, which keeps the network's own
output weights beta_0 (its A_0^+ from Eq. 6.5), and the project's default (ridge beta_0,
Eq. 2.32, the start of the Table 6.2 grid); RMSprop starts from the same beta_0."""
CLAUSES = (
    "EQLM moves the output weights much further in 100 updates than RMSprop updating only "
    "the output layer at a learning rate of 1e-5 or 1e-4",
    "raising RMSprop's learning rate tenfold raises its weight change about tenfold",
    "still well below EQLM's",
    "EQLM's change fluctuates more from step to step",
)
"""The claims of Figure 6.10's statement that :func:`check_claims` checks, in its words
and order (each a verbatim part of the data's ``statement``)."""
HALF_DECADE = math.sqrt(10.0)
"""What "much further" and "about tenfold" allow: half an order of magnitude."""
MORE_FLUCTUATION = 1.25
"""What "fluctuates more" asks: a quarter more than each RMSprop curve (a closer pair is
a tie, not a claim that holds)."""


def rmsprop_method(lr: float) -> str:
    """The method name of RMSprop at ``lr``: ``RMSprop 1e-05``."""
    return f"RMSprop {lr:g}"


def _host() -> str:
    return cpu_id().name


@contextlib.contextmanager
def _torch_threads(n: int) -> Iterator[None]:
    import torch

    before = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def _network(rng: np.random.Generator) -> Params:
    """Glorot weights of the Table 6.1 network for one agent, in its environment."""
    from agents.config import PRESET_ENVIRONMENTS, PRESETS
    from agents.qnet import init_params
    from lander.config import make_config

    scenario, overrides = PRESET_ENVIRONMENTS["pretraining"]
    env = make_config(scenario, **overrides)
    return init_params([env.obs_dim, *PRESETS["pretraining"].hidden, env.n_actions], [rng])


def _agent(init: Init, memory: Memory, seed: int) -> EQLMAgents:
    """One EQLM agent initialised from ``memory`` (every source of §6.2.2 the same)."""
    from agents.eqlm_agent import EQLMAgents, EQLMConfig

    params = _network(np.random.default_rng([seed, 0]))
    config = EQLMConfig(init=init, n_init=N_INIT)  # k = n_step + k_agent + k_random = 40
    target = [p.clone() for p in params]
    return EQLMAgents.from_pretrained(
        params, target, config, memory, memory, memory, [seed], [seed]
    )


def _batch_sizes() -> tuple[int, int]:
    """(n_step, k) of the EQLM defaults: k = n_step + k_agent + k_random = 4 + 18 + 18."""
    from agents.eqlm_agent import EQLMConfig

    c = EQLMConfig()
    return c.n_step, c.n_step + c.k_agent + c.k_random


# ------------------------------------------------------------------------- Table 6.9


def time_calls(
    fn: Callable[[], object],
    n: int,
    warmup: int,
    done: Callable[[int], None] | None = None,
) -> list[float]:
    """Wall time in ms of each of ``n`` calls of ``fn``, after ``warmup`` untimed calls.

    ``done(i)`` is told after the i-th timed call, outside the timed window.
    """
    for _ in range(warmup):
        fn()
    times: list[float] = []
    for i in range(1, n + 1):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
        if done is not None:
            done(i)
    return times


def duration_stats(times_ms: Sequence[float]) -> dict[str, float]:
    """mean, min, max and population std of the timings, as Table 6.9 gives them."""
    x = np.asarray(times_ms, dtype=np.float64)
    return {
        "mean": float(x.mean()),
        "min": float(x.min()),
        "max": float(x.max()),
        "std": float(x.std()),
    }


def update_timings(
    n: int, warmup: int, progress: Callable[[str, int], None] | None = None
) -> dict[str, list[float]]:
    """Per-update wall times (ms) of the Table 6.1 network at k = 40, one thread.

    Returns: what was timed -> the ``n`` timings.
    """
    from agents.eqlm import eqlm_update
    from agents.eqlm_agent import random_memory

    memory = random_memory(3 * N_INIT, SEED)
    n_step, k = _batch_sizes()
    recent = tuple(x[None] for x in memory.take(np.arange(n_step)))  # the same each time
    timed: dict[str, Callable[[], object]] = {}
    inits: tuple[Init, ...] = ("regularised", "thesis")
    agents = {init: _agent(init, memory, SEED) for init in inits}
    for init, agent in agents.items():
        timed[f"one update, {init} form"] = functools.partial(agent.update, recent)
    default = agents["regularised"]
    H, T = default.targets_for(tuple(x[None] for x in memory.take(np.arange(k))))

    def rls_only() -> None:
        eqlm_update(default.P, default.beta, H, T, default.symmetric, inplace=True)

    timed["the RLS step alone, regularised form"] = rls_only
    out: dict[str, list[float]] = {}
    with _torch_threads(THREADS):
        for what, fn in timed.items():

            def done(i: int, what: str = what) -> None:
                if progress is not None:
                    progress(what, i)

            out[what] = time_calls(fn, n, warmup, done)
    return out


def run_table_6_9(context: RunContext) -> Reproduction:
    """Our row of Table 6.9: this host's update times beside the thesis's PC.

    The number of timed updates is the catalogue's ``updates`` at ``context.scale``.
    """
    n = CATALOGUE["6.9"].work[context.scale][0].count("updates")  # type: ignore[index]
    warmup = WARMUP[context.scale]
    n_step, k = _batch_sizes()

    def progress(what: str, done: int) -> None:
        context.report(f"timing: {what}", done, n, "update")

    timings = update_timings(n, warmup, progress)
    host = f"this host ({_host()}, torch threads {THREADS})"
    pc = thesis_data().table("6.9").columns[0]  # ours go beside the thesis's desktop PC
    measured = tuple(
        Measured("update_duration_ms", duration_stats(t), f"ours: {host}, {what}", column=pc)
        for what, t in timings.items()
    )
    notes = (
        f"One update is what the agent does every n_step = {n_step} steps "
        f"(EQLMAgents.update): draw {k - n_step} transitions from its memories beside the "
        f"{n_step} newest, the features and targets of the k = {k} (forward passes of the "
        "frozen hidden layers and the target network, float32) and the gain-form RLS "
        "step on beta and P (float64). Action selection is not included. The newest "
        "transitions are the same at every update.",
        "regularised form: Eq. 2.32 initialisation, symmetric downdate P - W^T W (the "
        "project's default, used by the Table 6.2 grid); thesis form: Eq. 6.5 "
        "initialisation, non-symmetric downdate P - G H P.",
        f"Each update timed with time.perf_counter, {n} after {warmup} untimed warm-up "
        f"updates, torch threads {THREADS}, beside whatever else runs on this host; std "
        "is the population std.",
        f"The thesis's rows ran in TensorFlow (float32 by default): {pc} an i7-4790 at "
        "3.6 GHz; the Jetson Nano rows have no counterpart here. The check column "
        "compares two different machines: its ratio says how much faster or slower this "
        "host is, not that a number is wrong.",
        "Nothing is trained: no Ray, MLflow or stores; rerunning it times it again.",
    )
    budget = f"{n} timed EQLM updates after {warmup} warm-up updates, k = {k}, one agent"
    seeds = f"{SEED} (network and memory; the cost does not depend on them)"
    return Reproduction("6.9", measured, seeds, budget, notes, stored=False)


# ------------------------------------------------------------------------ Figure 6.10


@dataclass(frozen=True)
class Curve:
    """One method's path over the runs: distances from beta_0 and step sizes."""

    distance: np.ndarray
    """(runs, steps): ||beta_t - beta_0|| after update t = 1..steps (Figure 6.10's y)."""
    step: np.ndarray
    """(runs, steps): ||beta_t - beta_{t-1}||, the size of update t."""

    @property
    def steps(self) -> int:
        return int(self.distance.shape[1])

    def mean_at(self, t: int) -> float:
        """The run-averaged ||beta_t - beta_0|| after update ``t`` (1-based)."""
        return float(self.distance[:, t - 1].mean())

    @property
    def final(self) -> float:
        return self.mean_at(self.steps)

    @property
    def change(self) -> np.ndarray:
        """(steps,): the plotted curve's change at each update, d_t - d_{t-1} of the
        run-averaged distance d (d_0 = 0)."""
        return np.diff(self.distance.mean(axis=0), prepend=0.0)

    @property
    def change_std(self) -> float:
        """Std over the steps of :attr:`change` (in the units of beta)."""
        return float(self.change.std())

    @property
    def fluctuation(self) -> float:
        """:attr:`change_std` relative to the mean absolute change: how unevenly the
        plotted curve moves, whatever its scale (0 for a straight line)."""
        mean = float(np.abs(self.change).mean())
        return self.change_std / mean if mean > 0 else 0.0

    @property
    def back_share(self) -> float:
        """The share of updates 2..steps at which a run's distance from beta_0 fell."""
        if self.steps < 2:
            return 0.0
        return float((np.diff(self.distance, axis=1) < 0).mean())


def _path(beta0: np.ndarray, betas: Iterator[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    distance, step, previous = [], [], beta0
    for beta in betas:
        distance.append(float(np.linalg.norm(beta - beta0)))
        step.append(float(np.linalg.norm(beta - previous)))
        previous = beta
    return np.asarray(distance), np.asarray(step)


def _eqlm_betas(
    agents: EQLMAgents, P: np.ndarray, beta0: np.ndarray, batches: list[tuple[np.ndarray, ...]]
) -> Iterator[np.ndarray]:
    from agents.eqlm import eqlm_update

    beta = beta0.copy()
    for batch in batches:
        agents.beta = beta[None]
        H, T = agents.targets_for(batch, agent=0)
        P, beta = eqlm_update(P, beta, H, T, agents.symmetric)
        yield beta


def _rmsprop_betas(
    agents: EQLMAgents, beta0: np.ndarray, batches: list[tuple[np.ndarray, ...]], lr: float
) -> Iterator[np.ndarray]:
    """RMSprop on the output layer alone, on the DQN's loss (Eq. 2.10, mean squared TD
    error of the actions taken) with the DQN's RMSprop settings."""
    import torch

    from agents.config import PRESETS

    dqn = PRESETS["pretraining"]
    beta = torch.tensor(beta0, requires_grad=True)
    optimiser = torch.optim.RMSprop([beta], lr=lr, alpha=dqn.rms_alpha, eps=dqn.rms_eps)
    for batch in batches:
        agents.beta = beta.detach().numpy()[None]
        H, T = agents.targets_for(batch, agent=0)
        rows = np.arange(len(H))
        action = torch.from_numpy(batch[1].astype(np.int64))
        y = torch.from_numpy(T[rows, batch[1].astype(np.int64)])  # the TD targets
        q = (torch.from_numpy(H) @ beta)[torch.from_numpy(rows), action]
        loss = ((y - q) ** 2).mean()
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
        yield beta.detach().numpy().copy()


def weight_change_run(
    run: int, steps: int, network: Params | None = None
) -> dict[tuple[str, str], tuple[np.ndarray, ...]]:
    """One run of Figure 6.10: every start and method on one network and data stream.

    The run's network is ``network`` (a pretrained Table 6.1 network, batched as one
    agent), or else Glorot weights from ``[SEED, run]``; its random-policy transitions of
    the chapter-6 environment come from ``[SEED, run]`` alone: 3000 initialise A_0^+, then
    update t uses transitions 3000 + 40 (t - 1) ... + 40, the same for every method.

    It runs on :data:`THREADS` torch threads whatever the caller set: another thread count
    splits some float64 reductions otherwise (the last bit differs on an AMD EPYC).

    Returns: (start, method) -> (distances, step sizes), each (steps,).
    """
    with _torch_threads(THREADS):
        return _weight_change_run(run, steps, network)


def _weight_change_run(
    run: int, steps: int, network: Params | None
) -> dict[tuple[str, str], tuple[np.ndarray, ...]]:
    from agents.eqlm import init_regularised, init_thesis
    from agents.eqlm_agent import EQLMAgents, EQLMConfig, random_memory, split_network

    rng = np.random.default_rng([SEED, run])
    glorot = _network(rng)  # drawn either way: the data's seed follows it
    params = glorot if network is None else network
    _, k = _batch_sizes()
    memory = random_memory(3 * N_INIT + k * steps, int(rng.integers(2**31)))
    hidden, beta_net = split_network(params)
    target = [p.clone() for p in params]
    out: dict[tuple[str, str], tuple[np.ndarray, ...]] = {}
    for start, init in STARTS.items():
        config = EQLMConfig(init=init, n_init=N_INIT)
        agents = EQLMAgents(
            hidden,
            target,
            beta_net,
            np.zeros(0),
            config,
            memory,
            memory,
            [rng],
            init == "regularised",
        )
        H0, T0 = agents.targets_for(memory.take(np.arange(3 * N_INIT)), agent=0)
        if init == "thesis":
            beta0 = beta_net[0]
            P = init_thesis(beta0, H0, T0)
        else:
            P, beta0 = init_regularised(H0, T0, config.gamma_bar)
        batches = [
            memory.take(np.arange(3 * N_INIT + k * t, 3 * N_INIT + k * (t + 1)))
            for t in range(steps)
        ]
        out[(start, EQLM)] = _path(beta0, _eqlm_betas(agents, P, beta0, batches))
        for lr in LEARNING_RATES:
            out[(start, rmsprop_method(lr))] = _path(
                beta0, _rmsprop_betas(agents, beta0, batches, lr)
            )
    return out


def weight_change_curves(
    runs: int,
    steps: int,
    done: Callable[[int], None] | None = None,
    networks: Sequence[Params] | None = None,
) -> dict[tuple[str, str], Curve]:
    """Figure 6.10's curves: (start, method) -> :class:`Curve` over ``runs`` runs; run r
    starts from ``networks[r % len(networks)]`` where given (pretrained networks)."""
    per_run = []
    for run in range(runs):
        network = None if not networks else networks[run % len(networks)]
        per_run.append(weight_change_run(run, steps, network))
        if done is not None:
            done(run + 1)
    return {
        key: Curve(np.stack([r[key][0] for r in per_run]), np.stack([r[key][1] for r in per_run]))
        for key in per_run[0]
    }


def _ratio(a: float, b: float) -> str:
    return f"x{format_value(a / b)}" if b > 0 else "x inf"


def check_claims(curves: Mapping[str, Curve]) -> tuple[str, str, str, str]:
    """Our verdict on each clause of Figure 6.10's statement, from one start's curves.

    Args:
        curves: method (:data:`EQLM`, :func:`rmsprop_method` of each of
            :data:`LEARNING_RATES`) -> its curve.

    Returns:
        One ``yes: ...`` or ``no: ...`` per clause of :data:`CLAUSES`: EQLM moves
        much further (half a decade or more) than RMSprop at both rates; the tenfold rate
        gives about tenfold the change (within half a decade of x10); RMSprop at the high
        rate stays well below EQLM; EQLM's curve fluctuates more, by
        :data:`MORE_FLUCTUATION` at least (:attr:`Curve.fluctuation`, scale-free).
    """
    eqlm = curves[EQLM]
    low, high = (curves[rmsprop_method(lr)] for lr in sorted(LEARNING_RATES))
    lo_lr, hi_lr = (f"{lr:g}" for lr in sorted(LEARNING_RATES))
    after = f"after {eqlm.steps} updates"

    def verdict(holds: bool, detail: str) -> str:
        return f"{'yes' if holds else 'no'}: {detail}"

    e, lo, hi = eqlm.final, low.final, high.final
    further = verdict(
        e >= HALF_DECADE * lo and e >= HALF_DECADE * hi,
        f"{after}, EQLM {format_value(e)} vs {format_value(lo)} at {lo_lr} ({_ratio(e, lo)}) "
        f"and {format_value(hi)} at {hi_lr} ({_ratio(e, hi)})",
    )
    rate = hi / lo if lo > 0 else math.inf
    tenfold = verdict(
        abs(math.log10(rate) - 1.0) <= 0.5 if 0 < rate < math.inf else False,
        f"{format_value(hi)} at {hi_lr} vs {format_value(lo)} at {lo_lr} ({_ratio(hi, lo)})",
    )
    below = verdict(
        e >= HALF_DECADE * hi,
        f"EQLM {format_value(e)} vs {format_value(hi)} at {hi_lr} ({_ratio(e, hi)})",
    )
    f_e, f_lo, f_hi = eqlm.fluctuation, low.fluctuation, high.fluctuation
    fluctuates = verdict(
        f_e >= MORE_FLUCTUATION * f_lo and f_e >= MORE_FLUCTUATION * f_hi,
        f"fluctuation {format_value(f_e)} vs {format_value(f_lo)} at {lo_lr} and "
        f"{format_value(f_hi)} at {hi_lr}",
    )
    return further, tenfold, below, fluctuates


def checkpoints(steps: int) -> list[int]:
    """The updates the grid shows: 10, 50 and 100 where the run has them, and the last."""
    return sorted({t for t in (10, 50, 100) if t <= steps} | {steps})


def figure_comparison(curves: Mapping[tuple[str, str], Curve], statement: str) -> FigureComparison:
    """Our grid and the claim-by-claim check of Figure 6.10 (pure)."""
    starts = tuple(dict.fromkeys(start for start, _ in curves))
    steps = next(iter(curves.values())).steps
    ts = checkpoints(steps)
    head = (
        "start",
        "method",
        *(f"mean at {t}" for t in ts),
        f"std over runs at {steps}",
        "mean update size",
        "std of the curve's change",
        "fluctuation",
        "updates moving back",
    )
    rows = tuple(
        (
            start,
            method,
            *(format_value(c.mean_at(t)) for t in ts),
            format_value(float(c.distance[:, -1].std())),
            format_value(float(c.step.mean())),
            format_value(c.change_std),
            format_value(c.fluctuation),
            f"{100 * c.back_share:.0f}%",
        )
        for (start, method), c in curves.items()
    )
    verdicts = [
        check_claims({m: c for (s, m), c in curves.items() if s == start}) for start in starts
    ]
    missing = [c for c in CLAUSES if c not in statement]
    if missing:
        raise ValueError(f"Figure 6.10's statement no longer says {missing[0]!r}")
    claims = tuple(Claim(clause, tuple(v[i] for v in verdicts)) for i, clause in enumerate(CLAUSES))
    return FigureComparison(head, rows, starts, claims)


@dataclass(frozen=True, kw_only=True)
class FigureReproduction(Reproduction):
    """A figure's reproduction: its grid and claims instead of table rows."""

    figure: FigureComparison


def _write_png(curves: Mapping[tuple[str, str], Curve], path: Path) -> Path:
    import pandas as pd

    from agents.weight_change import plot_weight_change

    frame = pd.DataFrame(
        {"run": r, "step": t + 1, "method": f"{m} ({s} start)", "norm": c.distance[r, t]}
        for (s, m), c in curves.items()
        for r in range(c.distance.shape[0])
        for t in range(c.steps)
    )
    return plot_weight_change(frame, path)


def run_figure_6_10(context: RunContext) -> FigureReproduction:
    """Figure 6.10 in numbers and words: each clause of the thesis's statement checked."""
    from mlflow.tracking import MlflowClient

    from studies.kinds.eqlm_tasks import load_pretrained

    work = CATALOGUE["6.10"].work[context.scale][0]  # type: ignore[index]
    runs, steps = work.count("runs"), work.count("updates")
    grid, pretrained = pretrained_grid(context)
    client = MlflowClient(grid.uri)
    networks = [
        [p[None] for p in load_pretrained(client, pretrained[k])["params"]]
        for k in sorted(pretrained)
    ]
    curves = weight_change_curves(
        runs,
        steps,
        lambda done: context.report("weight-change runs", done, runs, "run"),
        networks,
    )
    figure = thesis_data().figure("6.10")
    png = _write_png(curves, context.stores / "figure_6.10.png")
    notes = (
        "||beta_t - beta_0|| after each update, averaged over the runs, as §6.3.4 defines "
        "it; beta is the output layer with its bias row (301 x 27).",
        f"Each run: a pretrained Table 6.1 network, run r starting from pretraining run "
        f"r mod {len(networks)} of the Table 6.2 grid at this scale (stored there), and "
        "random-policy transitions of the chapter-6 environment (raw state); 3000 "
        "initialise A_0^+, then 40 per update, the same for every method. EQLM in "
        "float64; RMSprop on the output layer alone, on "
        "the DQN's loss (mean squared TD error), rho 0.9, eps 1e-7, float64.",
        "Two starts: Eq. 6.5 keeps the network's beta_0 (the thesis's initialisation); "
        "Eq. 2.32 replaces it by the ridge solution on the 3000 (the project's default, "
        "gamma_bar 1e-3). RMSprop starts from the same beta_0 as EQLM in each.",
        "Verdicts: much further / well below = at least half a decade (x3.16); about "
        "tenfold = within half a decade of x10, both after the last update; fluctuation = "
        "the std over the steps of the plotted curve's change per update, divided by its "
        "mean absolute change (scale-free: EQLM moving further does not by itself make it "
        f"fluctuate more), more = at least x{MORE_FLUCTUATION:g} each RMSprop curve's. Mean "
        "update size: ||beta_t - beta_{t-1}||; updates moving back: "
        "the share of updates after which a run's distance from beta_0 fell.",
        "Curves (log scale, mean +- std over the runs): "
        f"{png.relative_to(context.stores.parent.parent)} beside this file, the only file "
        "written besides this one.",
        "Nothing is trained here beyond the grid's pretraining, which it runs or reads "
        "back; rerunning it recomputes the curves.",
    )
    budget = (
        f"{runs} runs x {steps} updates of k = 40; {len(STARTS)} starts x (EQLM, RMSprop at "
        f"{', '.join(f'{lr:g}' for lr in LEARNING_RATES)})"
    )
    seeds = f"runs 0-{runs - 1} (network and data of run r from [{SEED}, r])"
    return FigureReproduction(
        "6.10",
        (),
        seeds,
        budget,
        notes,
        figure=figure_comparison(curves, figure.statement),
    )


RUNNERS: dict[str, Runner] = {"6.9": run_table_6_9, "6.10": run_figure_6_10}
"""The IDs this module runs."""


__all__ = [
    "CLAUSES",
    "EQLM",
    "LEARNING_RATES",
    "RUNNERS",
    "STARTS",
    "Curve",
    "FigureReproduction",
    "check_claims",
    "checkpoints",
    "duration_stats",
    "figure_comparison",
    "run_figure_6_10",
    "run_table_6_9",
    "time_calls",
    "update_timings",
    "weight_change_curves",
    "weight_change_run",
]
