"""The chapter-6 tables of EQLM agents: the Pareto fronts of the grid (Tables 6.2, 6.3),
the chosen agent's tests (6.4, 6.5) and the changed environment (6.7, 6.8).

Every ID of a scale works in one experiment, ``reproduce-6-<scale>``, in the scale's
stores, and each starts by running (or resuming) what it builds on:

1. 6.2: the grid of :data:`SIZES` (``lander sweep`` of its spec: pretraining runs x
   initialisations x update seeds), and its Pareto front of the *mean* terminal
   xy-position, xy-velocity and z-velocity (§6.3.2: the agents "were evaluated ... based
   on the mean terminal position and velocity"). The pair carried on is the one with
   the most front members (ties: the pair of the member with the lowest mean z-velocity,
   then the lowest pair).
2. 6.3: more update seeds of that pair (``--refine P,I --extra-seeds N``) and their front
   of the *maximum* terminal xy-position, xy-velocity and z-velocity (§6.3.2: "the aim was
   to optimise for the worst-case performance"); the agent carried on is the member with
   the lowest mean z-velocity (§6.3.2 chose seed 25 for its mean velocities).
3. 6.4, 6.5: that agent rebuilt (its grid seeds, its online training episodes replayed),
   then flown on fresh test episodes with online updates, against the pretrained
   network with fixed weights (6.4), and with the optimiser flying the last 10 m against
   open-loop optimal flights from the 33 initial states of §5.4.1 (6.5).
4. 6.7, 6.8: the changed-environment kind (Table 6.6): that agent, forked into update
   seeds, trained online for N_ep episodes or not, then tested, with the 10 m descent and
   the open-loop flights for 6.8.

The test flights of 3 and 4 (:mod:`studies.reproduce.eqlm_flights`) are units of the
study engine stored as runs of the experiment and read back from there, so a rerun reuses
each finished unit and prints the same numbers.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from lander.vocabulary import (
    EPISODE_RETURN,
    GLIDESLOPE_OK,
    RUN_PRETRAIN,
    TAG_KIND,
    TAG_PRETRAIN,
    TERMINAL_METRICS,
    XY_POSITION,
    XY_VELOCITY,
    Z_VELOCITY,
    stored_scheme,
)
from studies.eqlm_grid import GridSpec
from studies.kinds.eqlm_seeds import GridSeeds
from studies.reproduce.catalogue import study_name
from studies.reproduce.eqlm_flights import (
    FRESH,
    HANDOVER_M,
    ChangedFlightsKind,
    Flight,
    FlightsKind,
    fly_chosen,
    fly_open_loop,
    fly_pretrained,
    fresh_seed,
    pretrained_env,
)
from studies.reproduce.result import Reproduction, RunContext, Runner
from studies.reproduce.table import Measured
from studies.reproduce.training import mean_ci

V_LIM_MPS, R_LIM_M = 2.0, 5.0
"""The goal of §4.2 that §6.3.3's rates count: landing under 2 m/s within 5 m."""
Cell = tuple[int, int, int]
"""(pretrain, init, seed) of the grid."""


@dataclass(frozen=True)
class Sizes:
    """What one scale runs beyond its grid spec."""

    grid_spec: str
    """The bundled eqlm-grid spec (its name is replaced by ``reproduce-6-<scale>``)."""
    extra_seeds: int
    """Table 6.3's further update seeds of the chosen pair."""
    test_episodes: int
    """Fresh test episodes of Tables 6.4 and 6.5 (the thesis: 5000)."""
    open_loop_ics: tuple[int, ...] | None
    """Which of the 33 initial states of §5.4.1 the open-loop flights of 6.5 start from."""
    open_loop_repeats: int
    """Open-loop flights per initial state, each with its own disturbances (thesis: 100)."""
    changed_seeds: int
    """Update seeds of the changed-environment agent (thesis: 10)."""
    changed_exponent: int
    """N_ep = 2^this online training episodes in the changed environment (thesis: 64)."""
    changed_test_episodes: int
    """Test episodes per seed in the changed environment (thesis: 500)."""
    changed_open_loop: int
    """Open-loop flights in the changed environment (thesis: 33 x 100)."""


SIZES: dict[str, Sizes] = {
    "full": Sizes("eqlm-grid.toml", 32, 5000, None, 100, 10, 6, 500, 3300),
    "reduced": Sizes("reproduce-6-reduced.toml", 8, 5000, None, 10, 10, 6, 500, 330),
    "smoke": Sizes("reproduce-6-smoke.toml", 2, 3, (0, 32), 1, 2, 1, 2, 2),
}


# --------------------------------------------------------------- the grid and choices


@dataclass(frozen=True)
class Grid:
    """The scale's grid: its spec, stores and where its runs are."""

    spec: GridSpec
    uri: str
    context: RunContext
    sizes: Sizes

    def run(self, kind: Any, stage: str) -> Any:
        """Run (or resume) ``kind`` on the grid's experiment, its bars named ``stage``."""
        from studies.engine import Engine, SweepOptions

        options = SweepOptions(
            tracking_uri=self.uri, ray_address=self.context.ray_address, root=self.context.stores
        )
        return Engine(kind, options).run(self.context.staged(stage))

    def _experiment(self) -> tuple[Any, Any]:
        """(an MlflowClient, the grid's experiment), after the grid has run."""
        from mlflow.tracking import MlflowClient

        client = MlflowClient(self.uri)
        found = client.get_experiment_by_name(self.spec.name)
        if found is None:
            raise RuntimeError(f"no experiment {self.spec.name!r}: the grid has not run")
        return client, found

    def cells(self) -> pd.DataFrame:
        """Every finished cell: pretrain, init, seed and the test summaries."""
        from studies.pareto import counted_runs, runs_frame

        client, experiment = self._experiment()
        frame = runs_frame(counted_runs(client, experiment.experiment_id))
        return frame.sort_values(["pretrain", "init", "seed"]).reset_index(drop=True)

    def pretrain_runs(self) -> dict[int, str]:
        """The finished pretraining runs by their number."""
        client, experiment = self._experiment()
        query = f"tags.`{TAG_KIND}` = '{RUN_PRETRAIN}'"
        return {
            int(r.data.tags[TAG_PRETRAIN]): r.info.run_id
            for r in client.search_runs([experiment.experiment_id], query)
            if r.info.status == "FINISHED"
        }

    def best_pretraining_run(self) -> int:
        """The pretraining run with the highest mean return over its last 100 training
        episodes (the thesis's pretrained agent of Figure 6.4 and Table 6.4)."""
        from studies.reproduce.selection import RULES, best_seed

        client, _ = self._experiment()
        returns = {
            k: [m.value for m in sorted(client.get_metric_history(r, EPISODE_RETURN), key=_step)]
            for k, r in self.pretrain_runs().items()
        }
        return best_seed(returns, RULES["last-100"])

    def seeds(self) -> GridSeeds:
        """The grid's seeds, by the scheme it was written with."""
        return GridSeeds(stored_scheme(self._experiment()[1].tags))


def _step(metric: Any) -> int:
    return int(metric.step)


def grid_of(context: RunContext) -> Grid:
    """The grid of ``context.scale``, its demonstration file made if missing."""
    from studies.eqlm_grid import load_grid_spec
    from studies.reproduce.demonstrations import demo_file
    from studies.spec_files import bundled_spec
    from studies.stores import default_tracking_uri

    sizes = SIZES[context.scale]
    context.stores.mkdir(parents=True, exist_ok=True)
    spec = load_grid_spec(bundled_spec(sizes.grid_spec))
    demos = str(demo_file(context))
    spec = spec.model_copy(
        update={
            "name": study_name("6.2", context.scale),
            "tracking_uri": None,
            "pretrain": spec.pretrain.model_copy(update={"demos": demos}),
        }
    )
    return Grid(spec, default_tracking_uri(context.stores), context, sizes)


TERMINALS = (XY_POSITION, XY_VELOCITY, Z_VELOCITY)
GRID_OBJECTIVES = tuple(f"mean_{key}" for key in TERMINALS)
"""Table 6.2's front (§6.3.2): the mean terminal xy-position, xy-velocity and z-velocity."""
REFINED_OBJECTIVES = tuple(f"max_{key}" for key in TERMINALS)
"""Table 6.3's front (§6.3.2, the worst case): their maxima over the test episodes."""
CHOOSE_BY = f"mean_{Z_VELOCITY}"


def front_of(cells: pd.DataFrame, objectives: tuple[str, ...]) -> pd.DataFrame:
    """The Pareto front of ``cells`` over ``objectives`` (all minimised), sorted by
    configuration."""
    from studies.pareto import pareto_front

    return pareto_front(cells, objectives).sort_values(["pretrain", "init", "seed"])


def choose_pair(front: pd.DataFrame) -> tuple[int, int]:
    """The pair with the most front members; ties: the pair of the member with the lowest
    mean z-velocity, then the lowest (pretrain, init)."""
    pairs = front.groupby(["pretrain", "init"])[CHOOSE_BY].agg(["size", "min"]).reset_index()
    pairs = pairs.sort_values(
        ["size", "min", "pretrain", "init"], ascending=[False, True, True, True]
    )
    first = pairs.iloc[0]
    return int(first["pretrain"]), int(first["init"])


def choose_seed(front: pd.DataFrame) -> int:
    """The member with the lowest mean z-velocity (ties: the lowest seed)."""
    return int(front.sort_values([CHOOSE_BY, "seed"]).iloc[0]["seed"])


def _grid_cells(context: RunContext) -> tuple[Grid, pd.DataFrame]:
    """Run (or resume) the grid; its cells without the refined seeds."""
    from studies.kinds.eqlm_grid import GridKind

    grid = grid_of(context)
    grid.run(GridKind(grid.spec), "Table 6.2 grid")
    cells = grid.cells()
    return grid, cells[cells["seed"] < grid.spec.seeds]


def pretrained_grid(context: RunContext) -> tuple[Grid, dict[int, str]]:
    """The Table 6.2 grid of ``context.scale``, run (or resumed), and its pretraining runs
    by number (Figure 6.10 starts from these networks)."""
    grid, _ = _grid_cells(context)
    return grid, grid.pretrain_runs()


def _refined(context: RunContext) -> tuple[Grid, tuple[int, int], pd.DataFrame]:
    """Table 6.3's seeds of the chosen pair, run (or resumed) after the grid."""
    from studies.kinds.eqlm_grid import GridKind

    grid, cells = _grid_cells(context)
    pair = choose_pair(front_of(cells, GRID_OBJECTIVES))
    grid.run(GridKind(grid.spec, pair, grid.sizes.extra_seeds), "Table 6.3 seeds")
    all_cells = grid.cells()
    mine = all_cells[
        (all_cells["pretrain"] == pair[0])
        & (all_cells["init"] == pair[1])
        & (all_cells["seed"] >= grid.spec.seeds)
    ]
    return grid, pair, mine


def chosen_cell(context: RunContext) -> tuple[Grid, tuple[int, int, int]]:
    """The agent Tables 6.4-6.8 carry on: (pretrain, init, seed)."""
    grid, pair, seeds = _refined(context)
    return grid, (*pair, choose_seed(front_of(seeds, REFINED_OBJECTIVES)))


# ------------------------------------------------------------------------- the tables


def stats(frame: pd.DataFrame, metric: str) -> dict[str, float]:
    """Mean, min, max and population std (as lander.stats' test tables) of ``metric``."""
    values = frame[metric].astype(float).dropna()
    return {
        "mean": float(values.mean()),
        "min": float(values.min()),
        "max": float(values.max()),
        "std": float(values.std(ddof=0)),
    }


def episode_rows(frame: pd.DataFrame, column: str, label: str) -> list[Measured]:
    """Each terminal metric of ``frame``'s episodes pooled; where the frame holds several
    agents (update seeds), with the 95 % interval of their means."""
    rows = []
    agents = frame["agent"].nunique() if "agent" in frame else 1
    one = len(frame) if agents == 1 else None  # a selected agent's episodes
    for m in TERMINAL_METRICS:
        per_agent = frame.groupby("agent")[m].mean() if "agent" in frame else None
        ci = mean_ci(per_agent.astype(float).tolist()) if per_agent is not None else None
        rows.append(Measured(m, stats(frame, m), label, column, ci, one))
    return rows


def _front_rows(
    front: pd.DataFrame, name: Callable[[Any], str], carried: Callable[[Any], bool]
) -> list[Measured]:
    """One column per front member (named by ``name``), as the thesis's table: mean and
    max of each objective; the members ``carried`` on are labelled so."""
    out = []
    for _, row in front.iterrows():
        label = "ours (carried on)" if carried(row) else "ours"
        for m in (XY_POSITION, XY_VELOCITY, Z_VELOCITY):
            values = {"mean": float(row[f"mean_{m}"]), "max": float(row[f"max_{m}"])}
            out.append(Measured(m, values, label, name(row)))
    return out


def _pooled(cells: pd.DataFrame, column: str) -> list[Measured]:
    """Every cell's test episodes pooled: the mean of the means (equal episode counts)
    and the largest max."""
    label = f"ours: {len(cells)} agents pooled"
    return [
        Measured(
            m,
            {"mean": float(cells[f"mean_{m}"].mean()), "max": float(cells[f"max_{m}"].max())},
            label,
            column,
        )
        for m in (XY_POSITION, XY_VELOCITY, Z_VELOCITY)
    ]


def touchdowns(what: str, frame: pd.DataFrame) -> str:
    """How many of ``frame``'s test episodes touched down and how many the time limit ended
    in flight (where the terminal state is then taken): one row per episode (``landed``,
    ``truncated``), or one per grid cell with its counts (and ``episodes``)."""
    if "episodes" in frame:  # grid cells: test counts
        total, landed, cut = (int(frame[c].sum()) for c in ("episodes", "landed", "truncated"))
    else:
        total = len(frame)
        landed = int(frame["landed"].astype(bool).sum())
        cut = int(frame["truncated"].astype(bool).sum())
    return (
        f"{what}: {landed} of {total} test episodes touched down and {cut} ended at the time "
        "limit still in flight, their terminal state taken there."
    )


def _grid_budget(grid: Grid) -> str:
    s = grid.spec
    return (
        f"{s.pretrain.runs} pretraining runs x {s.pretrain.episodes} episodes, "
        f"{s.pretrain.runs} x {s.inits} inits x {s.seeds} update seeds, "
        f"{s.eqlm_episodes} EQLM + {s.test_episodes} test episodes each"
    )


def run_table_6_2(context: RunContext) -> Reproduction:
    """Table 6.2: the grid's Pareto front (see the module docstring)."""
    grid, cells = _grid_cells(context)
    front = front_of(cells, GRID_OBJECTIVES)
    pair = choose_pair(front)
    measured = _front_rows(
        front,
        lambda r: f"ours: pre {r['pretrain']}, init {r['init']}, seed {r['seed']}",
        lambda r: (r["pretrain"], r["init"]) == pair,
    )
    measured += _pooled(cells, "ours: the whole grid")
    s = grid.spec
    notes = (
        f"{len(front)} of {len(cells)} agents are on the front of the mean terminal "
        "xy-position, xy-velocity and z-velocity over their test episodes (§6.3.2).",
        f"Carried on (Table 6.3): pretraining run {pair[0]}, init {pair[1]}, the pair with "
        "the most front members (ties: its member's lowest mean z-velocity).",
        "Run numbers are arbitrary, as in the thesis: our rows are not the thesis's agents.",
        touchdowns(f"The {len(cells)} agents", cells),
    )
    seeds = (
        f"pretraining runs 0-{s.pretrain.runs - 1}, inits 0-{s.inits - 1}, "
        f"update seeds 0-{s.seeds - 1}"
    )
    return Reproduction("6.2", tuple(measured), seeds, _grid_budget(grid), notes, front="mean")


def run_table_6_3(context: RunContext) -> Reproduction:
    """Table 6.3: the front of the chosen pair's further update seeds."""
    grid, pair, seeds = _refined(context)
    front = front_of(seeds, REFINED_OBJECTIVES)
    chosen = choose_seed(front)
    measured = _front_rows(
        front, lambda r: f"ours: seed {r['seed']}", lambda r: r["seed"] == chosen
    )
    measured += _pooled(seeds, f"ours: all {len(seeds)} seeds")
    first, last = grid.spec.seeds, grid.spec.seeds + grid.sizes.extra_seeds - 1
    notes = (
        f"Pretraining run {pair[0]}, init {pair[1]} (chosen in Table 6.2); update seeds "
        f"{first}-{last}, the grid's own seeds left out as the thesis's 32 were new ones.",
        f"The front is that of the maximum terminal xy-position, xy-velocity and z-velocity "
        f"over the test episodes (§6.3.2: the worst case): {len(front)} of {len(seeds)} seeds.",
        f"Carried on (Tables 6.4-6.8): seed {chosen}, the front member with the lowest mean "
        "z-velocity.",
        touchdowns(f"The {len(seeds)} seeds", seeds),
    )
    g = grid.spec
    episodes = f"{g.eqlm_episodes} EQLM + {g.test_episodes} test episodes"
    budget = f"{grid.sizes.extra_seeds} seeds x ({episodes})"
    used = f"update seeds {first}-{last}"
    return Reproduction("6.3", tuple(measured), used, budget, notes, front="max")


def _flights(context: RunContext, table: str) -> tuple[Grid, Cell, dict[str, pd.DataFrame]]:
    """Fly (or read back) the test flights of Table 6.4 or 6.5; frames by flight key."""
    grid, cell = chosen_cell(context)
    p, i, s = cell
    seeds, runs, z = grid.seeds(), grid.pretrain_runs(), grid.sizes
    args = (grid.spec.model_dump(), grid.uri, runs[p], seeds.replay_sample(p), seeds.cell(p, i, s))
    scheme = seeds.scheme
    test = fresh_seed(p, i, s, FRESH)
    where = f"p{p}-i{i}-s{s}"
    flights: dict[str, Flight] = {}
    if table == "6.4":
        flights[f"eqlm/{where}"] = (fly_chosen, (*args, test, z.test_episodes, False, scheme))
        ids = [runs[k] for k in sorted(runs)]
        flights[f"pretrained/{where}"] = (fly_pretrained, (grid.uri, ids, test, z.test_episodes))
    else:
        flights[f"eqlm-descent/{where}"] = (
            fly_chosen,
            (*args, test, z.test_episodes, True, scheme),
        )
        for k, env in _open_loop_envs(grid, runs[p]).items():
            flights[f"open-loop/{k}"] = (
                fly_open_loop,
                (env, z.open_loop_repeats, fresh_seed(k, 2)),
            )
    keyed = {f"{table}/{key}": flight for key, flight in flights.items()}
    frames = grid.run(FlightsKind(grid.spec.name, keyed), f"Table {table}")
    return grid, cell, {key: frames[f"{table}/{key}"] for key in flights}


def _open_loop_envs(grid: Grid, run_id: str) -> dict[int, dict[str, Any]]:
    """The pretraining env started at each initial state of §5.4.1 that the scale flies."""
    from mlflow.tracking import MlflowClient

    from lander.config import stored_env
    from lander.guidance.demos import demo_initial_conditions

    env = stored_env(pretrained_env(MlflowClient(grid.uri), run_id))
    ics = demo_initial_conditions()
    chosen = grid.sizes.open_loop_ics or tuple(range(len(ics)))
    out = {}
    for k in chosen:
        r0, v0 = ics[k]
        fixed = env.replace(
            handover_altitude_m=None,
            init_distribution="normal",
            init_position_mean_m=tuple(float(x) for x in r0),
            init_position_std_m=0.0,
            init_velocity_mean_mps=tuple(float(x) for x in v0),
            init_velocity_std_mps=0.0,
            init_mass_std_kg=0.0,
        )
        out[k] = fixed.to_dict()
    return out


def _chosen_label(cell: Cell) -> str:
    return f"ours: pre {cell[0]}, init {cell[1]}, seed {cell[2]}"


def run_table_6_4(context: RunContext) -> Reproduction:
    """Table 6.4: the pretrained network with fixed weights against the chosen agent."""
    grid, cell, frames = _flights(context, "6.4")
    p, best = cell[0], grid.best_pretraining_run()
    pretrained = next(f for k, f in frames.items() if k.startswith("pretrained/"))
    eqlm = next(f for k, f in frames.items() if k.startswith("eqlm/"))
    runs = grid.spec.pretrain.runs
    # §6.3.3 compares the EQLM agent with its own pretrained network with fixed weights:
    # the pretraining run it was initialised from, whatever the other runs did.
    measured = [
        *episode_rows(
            pretrained[pretrained.agent == p],
            "pretrained",
            f"ours: pretraining run {p}, the EQLM agent's own",
        ),
        *episode_rows(pretrained, "pretrained", f"ours: {runs} runs pooled"),
        *episode_rows(eqlm, "EQLM updates", _chosen_label(cell)),
    ]
    if best != p:
        measured[1:1] = episode_rows(
            pretrained[pretrained.agent == best],
            "pretrained",
            f"ours: pretraining run {best}, the best last-100 return (not the agent's own)",
        )
    n = grid.sizes.test_episodes
    notes = (
        f"The agent carried on from Table 6.3, rebuilt from its grid seeds and its "
        f"{grid.spec.eqlm_episodes} online training episodes, flies {n} fresh test episodes "
        "with online updates (k = 40, n_step = 4); the pretrained networks fly the same "
        "episodes with fixed weights.",
        "Fresh test episodes, not those the Pareto selection saw.",
        touchdowns(f"The {runs} pretrained networks", pretrained),
        touchdowns("The EQLM agent", eqlm),
    )
    seeds = f"pre {p}, init {cell[1]}, seed {cell[2]}; pretraining runs 0-{runs - 1}"
    return Reproduction("6.4", tuple(measured), seeds, f"{n} test episodes per agent", notes)


def _rates(frame: pd.DataFrame, column: str, label: str, floor_m: float) -> list[Measured]:
    """§6.3.3's rates, in %: landing under 2 m/s, within 5 m, the glideslope kept.

    The glideslope counts an episode that reached the ground with its glideslope kept (one
    still in flight at the time limit has not landed), under the success test's reading
    (the states above ``floor_m``) and, beside it, Eq. 4.5 as written (every state)."""
    speed = np.hypot(frame[XY_VELOCITY].astype(float), frame[Z_VELOCITY].astype(float))
    landed = frame["landed"].astype(bool)
    rates = [
        ("speed_under_limit", label, speed < V_LIM_MPS),
        ("position_under_limit", label, frame[XY_POSITION].astype(float) < R_LIM_M),
        (
            "glideslope_satisfied",
            f"{label}; states above {floor_m:g} m",
            landed & frame[GLIDESLOPE_OK].astype(bool),
        ),
    ]
    if "glideslope_ok_all" in frame:
        every = landed & frame["glideslope_ok_all"].astype(bool)
        rates.append(("glideslope_satisfied", f"{label}; every state (Eq. 4.5 as written)", every))
    return [
        Measured(metric, {"rate": 100.0 * float(np.mean(ok))}, shown, column, episodes=len(frame))
        for metric, shown, ok in rates
    ]


def _floor_m(grid: Grid) -> float:
    """The glideslope floor of the grid's environment (its success test's reading)."""
    from lander.config import make_config

    p = grid.spec.pretrain
    return make_config(p.scenario, **p.env_overrides).gs_floor_m


def _open_loop(frames: list[pd.DataFrame]) -> tuple[pd.DataFrame, int]:
    """The open-loop flights whose plan was found, and how many were not."""
    flown = pd.concat(frames, ignore_index=True)
    ok = flown[flown["status"] == "optimal"]
    return ok, len(flown) - len(ok)


def _unsolved(frame: pd.DataFrame) -> int:
    """Hand-overs at 10 m for which the optimiser found no plan."""
    status = frame.get("guidance_status")
    return 0 if status is None else int((status.dropna() != "optimal").sum())


DESCENT, OPEN_LOOP = "EQLM updates + 10 m descent", "full optimal trajectories"
"""The columns of Tables 6.5 and 6.8."""


def run_table_6_5(context: RunContext) -> Reproduction:
    """Table 6.5: the chosen agent with the 10 m descent against open-loop flights."""
    grid, cell, frames = _flights(context, "6.5")
    z = grid.sizes
    descent = next(f for k, f in frames.items() if k.startswith("eqlm-descent/"))
    loops, failed = _open_loop([f for k, f in frames.items() if k.startswith("open-loop/")])
    n_ics = len(z.open_loop_ics) if z.open_loop_ics else 33
    measured = [
        *episode_rows(descent, DESCENT, _chosen_label(cell)),
        *(
            episode_rows(loops, OPEN_LOOP, f"ours: {n_ics} initial states x {z.open_loop_repeats}")
            if len(loops)
            else []
        ),
        *_rates(descent, DESCENT, _chosen_label(cell), _floor_m(grid)),
    ]
    notes = (
        f"The agent of Table 6.4 on the same {z.test_episodes} fresh test episodes, with the "
        f"optimiser taking over at {HANDOVER_M:g} m (to r = v = 0 below the agent's own xy); "
        f"{_unsolved(descent)} hand-overs found no plan and fell freely.",
        f"Open loop: the optimal plan from each of {n_ics} initial states of §5.4.1, flown "
        f"{z.open_loop_repeats} time(s) with fresh disturbances; {failed} plans not found.",
        touchdowns("The EQLM agent (an episode that reaches 10 m hands over)", descent),
    )
    seeds = f"pre {cell[0]}, init {cell[1]}, seed {cell[2]}"
    budget = f"{z.test_episodes} test episodes; {n_ics} x {z.open_loop_repeats} open-loop flights"
    return Reproduction("6.5", tuple(measured), seeds, budget, notes)


def _changed(context: RunContext, table: str) -> tuple[Grid, Cell, dict[str, pd.DataFrame]]:
    grid, cell = chosen_cell(context)
    z = grid.sizes
    kind = ChangedFlightsKind(
        grid.spec,
        cell,
        table,
        z.changed_seeds,
        z.changed_exponent,
        z.changed_test_episodes,
        z.changed_open_loop,
    )
    frames = grid.run(kind, f"Table {table}")
    return grid, cell, frames


def _changed_budget(z: Sizes) -> str:
    return (
        f"{z.changed_seeds} seeds x (N_ep = {2**z.changed_exponent} online episodes, "
        f"{z.changed_test_episodes} test episodes)"
    )


def run_table_6_7(context: RunContext) -> Reproduction:
    """Table 6.7: offline against online EQLM updates in the changed environment."""
    grid, cell, frames = _changed(context, "6.7")
    z = grid.sizes
    pooled = f"ours: {z.changed_seeds} seeds x {z.changed_test_episodes} pooled"
    offline = next(f for k, f in frames.items() if "/offline/" in k)
    online = next(f for k, f in frames.items() if "/online-" in k)
    measured = [
        *episode_rows(offline, "offline updated", pooled),
        *episode_rows(online, "online updated", pooled),
    ]
    notes = (
        f"The agent carried on from Table 6.3 ({_chosen_label(cell)[6:]}) after its "
        f"{grid.spec.eqlm_episodes} offline EQLM episodes, forked into {z.changed_seeds} "
        "update seeds in the changed environment of Table 6.6 (N(-500, 100) N "
        "disturbances): tested without further updates (offline), or after "
        f"N_ep = {2**z.changed_exponent} online training episodes, testing with updates (online).",
        touchdowns("Offline", offline),
        touchdowns("Online", online),
    )
    seeds = f"{_chosen_label(cell)[6:]}; changed-environment seeds 0-{z.changed_seeds - 1}"
    return Reproduction("6.7", tuple(measured), seeds, _changed_budget(z), notes)


def run_table_6_8(context: RunContext) -> Reproduction:
    """Table 6.8: the changed environment with the 10 m descent, against open loop."""
    grid, cell, frames = _changed(context, "6.8")
    z = grid.sizes
    online = next(f for k, f in frames.items() if "/online-" in k)
    loops, failed = _open_loop([f for k, f in frames.items() if "/open-loop/" in k])
    pooled = f"ours: {z.changed_seeds} seeds x {z.changed_test_episodes} pooled"
    measured = [
        *episode_rows(online, DESCENT, pooled),
        *(episode_rows(loops, OPEN_LOOP, f"ours: {len(loops)} flights") if len(loops) else []),
    ]
    notes = (
        f"The online-updated agents of Table 6.7 (N_ep = {2**z.changed_exponent}) with the "
        f"optimiser taking over at {HANDOVER_M:g} m; {_unsolved(online)} hand-overs found no "
        "plan and fell freely.",
        f"Open loop: {z.changed_open_loop} optimal plans from Table 6.6's initial-state "
        f"distribution, flown with its disturbances; {failed} plans not found.",
        touchdowns("The EQLM agents (an episode that reaches 10 m hands over)", online),
    )
    seeds = f"{_chosen_label(cell)[6:]}; changed-environment seeds 0-{z.changed_seeds - 1}"
    budget = f"{_changed_budget(z)}; {z.changed_open_loop} open-loop flights"
    return Reproduction("6.8", tuple(measured), seeds, budget, notes)


RUNNERS: dict[str, Runner] = {
    "6.2": run_table_6_2,
    "6.3": run_table_6_3,
    "6.4": run_table_6_4,
    "6.5": run_table_6_5,
    "6.7": run_table_6_7,
    "6.8": run_table_6_8,
}
"""The IDs this module runs."""


__all__ = [
    "GRID_OBJECTIVES",
    "REFINED_OBJECTIVES",
    "RUNNERS",
    "SIZES",
    "Grid",
    "Sizes",
    "choose_pair",
    "choose_seed",
    "chosen_cell",
    "front_of",
    "grid_of",
    "pretrained_grid",
]
