"""What ``lander reproduce`` regenerates, and what each result needs at each scale.

Scales: ``full`` is the thesis's budget (where the thesis does not state one, ours, said
so in the entry's notes); ``reduced`` is the largest that finishes in about 2 hours of
wall time on a 2-core machine by the model of :mod:`studies.reproduce.budget`; ``smoke``
runs in seconds, for the test suite. Test episodes at ``full`` follow the thesis's own
protocol for the table (5000 per agent for chapters 4-5 and Appendix A, 500 for Tables
6.2 and 6.3, the optimiser's rows as the thesis ran them); the agent a table shows is
chosen by the thesis's rule (:mod:`studies.reproduce.selection`), never by its test.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Literal

from studies.reproduce.budget import Work, dqn, eqlm, fixed, ppo, study, wall_minutes
from studies.reproduce.selection import RULES, Rule

Scale = Literal["full", "reduced", "smoke"]
SCALES: tuple[Scale, ...] = ("full", "reduced", "smoke")

KDEMO_SWEEP = "lander sweep studies/specs/kdemo-grid.toml"
"""Table 5.4's columns are points of this grid."""

# Network cost relative to the reward-optimised set on the shaped state (budget.py's model:
# weights x minibatch, 70 % of a step): area 0.93, raw-area 1.43, raw-reward 2.0, raw-reward
# with Appendix A's 147 actions 2.48, reward-optimised on the raw state (7 inputs, not 5)
# 1.01, pretraining 3.82.
AREA, RAW_AREA, RAW_REWARD, APPENDIX_A, KDEMO, PRETRAIN = 0.93, 1.43, 2.0, 2.48, 1.01, 3.82
SEARCHED = 1.7
"""A search trial's mean network: three layers uniform over 50-300 units and a minibatch
uniform over 32-128 (the chapter-4 spaces) cost 1.7 on either state."""


@dataclass(frozen=True)
class Entry:
    """One result of the thesis that ``lander reproduce`` regenerates."""

    id: str
    title: str
    work: Mapping[Scale, tuple[Work, ...]]
    selection: Mapping[str, Rule]
    """Thesis column ("" for every column) -> the rule that picks the agent it shows."""
    after: tuple[str, ...] = ()
    """IDs whose results this one starts from (run those first)."""
    notes: tuple[str, ...] = field(default=())
    in_sequence: bool = False
    """Its works run one after the other (else side by side)."""
    study: str | None = None
    """The part of its experiments' names after ``reproduce-`` (None: its ID): the IDs
    6.2-6.8 share Table 6.2's grid, ``reproduce-6-<scale>``."""
    demonstrations: bool = False
    """It trains from the raw-state demonstration file of the scale's stores (made on
    first use)."""

    def minutes(self, scale: Scale) -> float:
        """Estimated wall time at ``scale`` on 2 cores (upstream IDs not included)."""
        works = self.work[scale]
        if self.in_sequence:
            return sum(wall_minutes((w,)) for w in works)
        return wall_minutes(works)


def _scales(
    full: tuple[Work, ...], reduced: tuple[Work, ...], smoke: tuple[Work, ...]
) -> dict[Scale, tuple[Work, ...]]:
    return {"full": full, "reduced": reduced, "smoke": smoke}


def _chapter4(
    table_id: str,
    title: str,
    presets: tuple[str, str],
    costs: tuple[float, float],
    state: str,
    full_seeds: int,
    reduced_seeds: int,
    note: str,
) -> Entry:
    def both(seeds: int, episodes: int, test: int) -> tuple[Work, ...]:
        return tuple(
            dqn(f"lander train --preset {p} --state {state}", seeds, episodes, test, c)
            for p, c in zip(presets, costs, strict=True)
        )

    return Entry(
        table_id,
        title,
        _scales(both(full_seeds, 4000, 5000), both(reduced_seeds, 4000, 5000), both(2, 3, 5)),
        {"area-optimised": RULES["area"], "reward-optimised": RULES["reward"]},
        notes=(note,),
    )


def _search(
    table_id: str,
    title: str,
    specs: tuple[str, str],
    reduced_trials: int,
    after: str,
) -> Entry:
    def both(trials: int, seeds: int, episodes: int, test: int) -> tuple[Work, ...]:
        return tuple(
            study(f"lander sweep studies/specs/{s}", trials, seeds, episodes, test, SEARCHED)
            for s in specs
        )

    return Entry(
        table_id,
        title,
        _scales(both(100, 8, 4000, 5000), both(reduced_trials, 4, 500, 5000), both(2, 2, 2, 5)),
        {"": RULES["trial-loss"]},
        notes=(
            "The thesis does not say how many evaluations its searches ran; full uses the "
            "specs' 100 trials.",
            f"The chosen trial is trained again on its seeds (one trial more than the "
            f"search) and every seed tested as in Table {after}; TPE takes over from random "
            "sampling after half the trials (after the specs' 10 at full scale).",
            "Both searches use sampler seed 0 over the same space, so their random start-up "
            "trials are the same configurations, scored by the two losses: what they then "
            "choose differs by the loss, not by the draw (the thesis ran them separately). "
            "At reduced scale's 500 episodes the reward loss averages the whole run, as the "
            "area loss does, so the two rank trials nearly alike and may choose alike.",
        ),
    )


ONE_AGENT_STEPS_PER_S = 450.0
"""Steps/s of one EQLM agent updating alone (Tables 6.4-6.8 fly the carried-on agent on its
own: its episodes follow one another), measured on this 2-core machine while busy."""


def _one_agent(what: str, counts: tuple[tuple[str, int], ...], episodes: int, solves: int) -> Work:
    """One EQLM agent flying ``episodes`` episodes of 371 steps on one core, and
    ``solves`` optimal-control problems (10 m descents, open-loop flights)."""
    return fixed(what, counts, episodes * 371 / ONE_AGENT_STEPS_PER_S + solves * 0.25)


def _table_6_4(replay: int, test: int, runs: int) -> tuple[Work, ...]:
    return (
        _one_agent(
            f"carried-on EQLM agent: {replay} training episodes replayed, then tested",
            (("test episodes", test),),
            replay + test,
            0,
        ),
        eqlm(
            f"{runs} pretrained networks, fixed weights",
            (("test episodes", test),),
            runs * test // 8,
        ),
    )


def _table_6_5(replay: int, test: int, ics: int, repeats: int) -> tuple[Work, ...]:
    return (
        _one_agent(
            "carried-on EQLM agent + 10 m optimal descent",
            (("test episodes", test),),
            replay + test,
            test,
        ),
        fixed(
            f"open-loop optimal flights: {ics} initial states x {repeats}",
            (("test episodes", ics * repeats),),
            ics * repeats * 0.25,
        ),
    )


def _table_6_7(replay: int, seeds: int, n_ep: int, test: int) -> tuple[Work, ...]:
    return tuple(
        _one_agent(
            f"lander changed-env kind, {mode}: the carried-on agent x {seeds} seeds",
            (("seeds", seeds), ("online episodes", n), ("test episodes", test)),
            replay + seeds * (n + test) // 4,
            0,
        )
        for mode, n in (("offline", 0), (f"N_ep = {n_ep}", n_ep))
    )


def _table_6_8(replay: int, seeds: int, n_ep: int, test: int, loops: int) -> tuple[Work, ...]:
    return (
        _one_agent(
            f"lander changed-env --terminal-descent, N_ep = {n_ep}: carried-on agent x {seeds}",
            (("seeds", seeds), ("online episodes", n_ep), ("test episodes", test)),
            replay + seeds * (n_ep + test) // 4,
            seeds * test,
        ),
        fixed(
            "open-loop optimal flights, Table 6.6's initial states",
            (("test episodes", loops),),
            loops * 0.25,
        ),
    )


CATALOGUE: dict[str, Entry] = {
    e.id: e
    for e in (
        _search(
            "4.3",
            "Table 4.3: hyperparameters TPE chooses on the shaped state, both losses",
            ("ch4-shaped-area.toml", "ch4-shaped-reward.toml"),
            6,
            "4.4",
        ),
        _chapter4(
            "4.4",
            "Table 4.4: the area- and reward-optimised DQN agents, shaped state",
            ("area-optimised", "reward-optimised"),
            (AREA, 1.0),
            "shaped",
            50,
            8,
            "The thesis trained 50 runs per set (§4.3.3) and tested the best one.",
        ),
        Entry(
            "4.5",
            "Table 4.5: a PPO agent with continuous thrust",
            _scales(
                (ppo("lander train --preset ppo-gaudet", 1, 40_000, 5000),),
                (ppo("lander train --preset ppo-gaudet", 2, 20_000, 5000),),
                (ppo("lander train --preset ppo-gaudet", 1, 3, 5),),
            ),
            {"PPO": RULES["last-100"]},
            notes=(
                "The thesis gives no PPO budget: ours is 40,000 episodes, an order of "
                "magnitude beyond DQN's 4000 as its Figure 4.9 shows.",
                "The thesis shows one agent; with several seeds we apply §5.4.4's rule.",
            ),
        ),
        _search(
            "4.6",
            "Table 4.6: hyperparameters TPE chooses on the raw state, both losses",
            ("ch4-raw-area.toml", "ch4-raw-reward.toml"),
            6,
            "4.7",
        ),
        _chapter4(
            "4.7",
            "Table 4.7: the two DQN agents on the raw state",
            ("raw-area", "raw-reward"),
            (RAW_AREA, RAW_REWARD),
            "raw",
            1,
            2,
            "The thesis trained one run per set (§4.3.4); reduced trains two, for a spread.",
        ),
        Entry(
            "5.2",
            "Table 5.2: the 33 demonstrations, optimiser and discretisation heuristic",
            _scales(
                (fixed("optimiser + heuristic, 100 nodes", (("initial conditions", 33),), 25),),
                (fixed("optimiser + heuristic, 100 nodes", (("initial conditions", 33),), 25),),
                (fixed("optimiser + heuristic, 100 nodes", (("initial conditions", 3),), 4),),
            ),
            {"": RULES["none"]},
            notes=("Deterministic: no seeds; reduced is full, it takes under a minute.",),
        ),
        Entry(
            "5.4",
            "Table 5.4: DQN without and with demonstrations (k_demo = 0, 26), raw state",
            _scales(
                tuple(dqn(f"{KDEMO_SWEEP}, k_demo = {k}", 8, 6000, 5000, KDEMO) for k in (0, 26)),
                tuple(dqn(f"{KDEMO_SWEEP}, k_demo = {k}", 8, 2500, 5000, KDEMO) for k in (0, 26)),
                tuple(dqn(f"{KDEMO_SWEEP}, k_demo = {k}", 2, 3, 5, KDEMO) for k in (0, 26)),
            ),
            {"k_demo = 0": RULES["last-100"], "k_demo = 26": RULES["last-100"]},
            after=("5.2",),
            demonstrations=True,
            notes=(
                "Needs the raw-state demonstration file (lander demos --state raw).",
                "Table 5.3's hyperparameters: the reward-optimised set of Table 4.3 (tuned "
                "on the shaped state), on the raw state, k + k_demo = 104.",
                "The thesis trained k_demo = 0, 26, 52, 78 and 104 for its learning curves "
                "(Figure 5.6); the table compares 0 and 26, the two trained here at every "
                "scale (the spec's grid runs all five).",
            ),
        ),
        Entry(
            "6.2",
            "Table 6.2: the Pareto front of the 8 x 8 x 8 EQLM grid",
            _scales(
                (
                    fixed("the 33 raw-state demonstrations", (("initial conditions", 33),), 25),
                    dqn(
                        "pretraining preset, disturbed, with demonstrations",
                        8,
                        10_000,
                        0,
                        PRETRAIN,
                        371,
                    ),
                    eqlm(
                        "lander sweep studies/specs/eqlm-grid.toml: cells",
                        (("cells", 512), ("EQLM episodes", 500), ("test episodes", 500)),
                        512 * 1000,
                    ),
                ),
                (
                    fixed("the 33 raw-state demonstrations", (("initial conditions", 33),), 25),
                    dqn(
                        "pretraining preset, disturbed, with demonstrations",
                        4,
                        1000,
                        0,
                        PRETRAIN,
                        371,
                    ),
                    eqlm(
                        "lander sweep studies/specs/reproduce-6-reduced.toml: cells "
                        "(4 pretraining x 2 inits x 4 seeds)",
                        (("cells", 32), ("EQLM episodes", 250), ("test episodes", 500)),
                        32 * 750,
                    ),
                ),
                (
                    fixed("3 raw-state demonstrations", (("initial conditions", 3),), 4),
                    fixed(
                        "lander sweep studies/specs/reproduce-6-smoke.toml",
                        (("pretraining runs", 2), ("cells", 8), ("test episodes", 2)),
                        15,
                    ),
                ),
            ),
            {"": RULES["pareto"]},
            study="6",
            demonstrations=True,
            notes=(
                "Pretraining makes the raw-state demonstration file in the stores first "
                "(as lander demos --state raw).",
                "The IDs 6.2-6.8 of a scale share one experiment, reproduce-6-<scale>; each "
                "runs (or resumes) the IDs it builds on.",
            ),
            in_sequence=True,
        ),
        Entry(
            "6.3",
            "Table 6.3: the Pareto front of more update seeds of the chosen pair",
            _scales(
                (
                    eqlm(
                        "lander sweep studies/specs/eqlm-grid.toml --refine P,I --extra-seeds 32",
                        (("seeds", 32), ("EQLM episodes", 500), ("test episodes", 500)),
                        32 * 1000,
                    ),
                ),
                (
                    eqlm(
                        "lander sweep studies/specs/reproduce-6-reduced.toml "
                        "--refine P,I --extra-seeds 8",
                        (("seeds", 8), ("EQLM episodes", 250), ("test episodes", 500)),
                        8 * 750,
                    ),
                ),
                (
                    eqlm(
                        "lander sweep studies/specs/reproduce-6-smoke.toml "
                        "--refine P,I --extra-seeds 2",
                        (("seeds", 2), ("EQLM episodes", 2), ("test episodes", 2)),
                        8,
                    ),
                ),
            ),
            {"": RULES["pareto"]},
            after=("6.2",),
            notes=("The front of the new seeds only: the thesis's 32 were new ones.",),
        ),
        Entry(
            "6.4",
            "Table 6.4: the pretrained agent against the chosen EQLM agent",
            _scales(_table_6_4(500, 5000, 8), _table_6_4(250, 5000, 4), _table_6_4(2, 3, 2)),
            {"pretrained": RULES["last-100"], "EQLM updates": RULES["carried"]},
            after=("6.3",),
            notes=(
                "Fresh test episodes, not those the Pareto selection saw; every pretrained "
                "network flies the same ones with fixed weights.",
                "Pretrained: the run with the best last-100 training return (as the thesis's "
                "Figure 6.4), and every run pooled.",
            ),
        ),
        Entry(
            "6.5",
            "Table 6.5: EQLM + 10 m optimal descent against open-loop optimal flights",
            _scales(
                _table_6_5(500, 5000, 33, 100),
                _table_6_5(250, 5000, 33, 10),
                _table_6_5(2, 3, 2, 1),
            ),
            {
                "EQLM updates + 10 m descent": RULES["carried"],
                "full optimal trajectories": RULES["none"],
            },
            after=("6.3",),
            notes=("Reduced flies each of the 33 initial states 10 times, not 100.",),
        ),
        Entry(
            "6.7",
            "Table 6.7: offline against online EQLM updates in the changed environment",
            _scales(
                _table_6_7(500, 10, 64, 500),
                _table_6_7(250, 10, 64, 500),
                _table_6_7(2, 2, 2, 2),
            ),
            {"": RULES["carried"]},
            after=("6.3",),
            notes=(
                "The carried-on agent after its offline EQLM episodes, forked into the "
                "changed-environment kind's update seeds.",
            ),
        ),
        Entry(
            "6.8",
            "Table 6.8: the changed environment with the 10 m descent, against open loop",
            _scales(
                _table_6_8(500, 10, 64, 500, 3300),
                _table_6_8(250, 10, 64, 500, 330),
                _table_6_8(2, 2, 2, 2, 2),
            ),
            {
                "EQLM updates + 10 m descent": RULES["carried"],
                "full optimal trajectories": RULES["none"],
            },
            after=("6.3",),
            notes=("Reduced flies 330 open-loop flights, not 3300.",),
        ),
        Entry(
            "6.9",
            "Table 6.9: time of one EQLM update, this host beside the thesis's hardware",
            _scales(
                (fixed("EQLM updates of the Table 6.1 network, k = 40", (("updates", 500),), 5),),
                (fixed("EQLM updates of the Table 6.1 network, k = 40", (("updates", 500),), 5),),
                (fixed("EQLM updates of the Table 6.1 network, k = 40", (("updates", 20),), 1),),
            ),
            {"": RULES["none"]},
            notes=(
                "The thesis does not say over how many updates; we time 500 (Figure 6.11).",
                "Each count is timed three ways: the agent's update in the regularised and the "
                "Eq. 6.5 form, and the RLS step alone. A timing: no Ray, MLflow or stores.",
            ),
        ),
        Entry(
            "6.10",
            "Figure 6.10: output-weight change, EQLM against RMSprop (compared in words)",
            _scales(
                (fixed("weight-change runs", (("runs", 8), ("updates", 100)), 30),),
                (fixed("weight-change runs", (("runs", 8), ("updates", 100)), 30),),
                (fixed("weight-change runs", (("runs", 2), ("updates", 10)), 5),),
            ),
            {"": RULES["none"]},
            after=("6.2",),
            notes=(
                "EQLM against RMSprop at 1e-5 and 1e-4 on the output layer alone, from the "
                "Eq. 6.5 start (the thesis's) and the Eq. 2.32 start (the project's default).",
                "Starts from the pretrained networks of Table 6.2's grid at the same scale "
                "(run first if not stored); the curves go to a PNG.",
            ),
        ),
        Entry(
            "A.3",
            "Table A.3: the polynomial target velocity of Appendix A, raw state",
            _scales(
                (
                    dqn(
                        "lander sweep studies/specs/appendix-a.toml",
                        32,
                        10_000,
                        5000,
                        APPENDIX_A,
                        500,
                    ),
                ),
                (
                    dqn(
                        "lander sweep studies/specs/appendix-a.toml",
                        16,
                        1200,
                        5000,
                        APPENDIX_A,
                        500,
                    ),
                ),
                (dqn("lander sweep studies/specs/appendix-a.toml", 2, 3, 5, APPENDIX_A, 500),),
            ),
            {"": RULES["last-100"]},
            notes=(
                "The thesis gives no hyperparameters for this agent; the spec uses raw-reward.",
            ),
        ),
    )
}


def check_request(result_id: str, scale: str) -> None:
    """Refuse an unknown ID or scale with a one-line error naming the allowed ones."""
    if result_id not in CATALOGUE:
        raise ValueError(f"ID {result_id!r} is unknown; allowed: {', '.join(CATALOGUE)}")
    if scale not in SCALES:
        raise ValueError(f"--scale {scale!r} is unknown; allowed: {', '.join(SCALES)}")


def study_name(result_id: str, *parts: str) -> str:
    """The name of a study (and its MLflow experiment) of ``result_id`` in the stores:
    ``reproduce-4.3`` and then ``parts``, e.g. ``study_name("4.3", "area", "reduced")``."""
    entry = CATALOGUE[result_id]
    return "-".join((f"reproduce-{entry.study or entry.id}", *parts))


def upstream(result_id: str) -> list[str]:
    """Every ID that ``result_id`` builds on, directly or through another, in the order
    they run (the farthest first)."""
    found: list[str] = []
    todo = list(CATALOGUE[result_id].after)
    while todo:
        nearer = todo.pop()
        if nearer not in found:
            found.insert(0, nearer)
            todo += CATALOGUE[nearer].after
    return found


__all__ = ["CATALOGUE", "SCALES", "Entry", "Scale", "check_request", "study_name", "upstream"]
