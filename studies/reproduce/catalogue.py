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

# Network cost relative to the reward-optimised set on the shaped state (budget.py's model:
# weights x minibatch, 70 % of a step): area 0.93, raw-area 1.43, raw-reward 2.0, raw-reward
# with Appendix A's 147 actions 2.48, raw-reward at k + k_demo = 104 1.77, pretraining 3.82.
AREA, RAW_AREA, RAW_REWARD, APPENDIX_A, KDEMO, PRETRAIN = 0.93, 1.43, 2.0, 2.48, 1.77, 3.82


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
    costs: tuple[float, float],
    reduced_trials: int,
    after: str,
) -> Entry:
    def both(trials: int, seeds: int, episodes: int, test: int) -> tuple[Work, ...]:
        return tuple(
            study(f"lander sweep studies/specs/{s}", trials, seeds, episodes, test, c)
            for s, c in zip(specs, costs, strict=True)
        )

    return Entry(
        table_id,
        title,
        _scales(both(100, 8, 4000, 5000), both(reduced_trials, 4, 500, 5000), both(2, 2, 3, 5)),
        {"": RULES["trial-loss"]},
        notes=(
            "The thesis does not say how many evaluations its searches ran; full uses the "
            "specs' 100 trials.",
            f"The chosen trial's seeds are tested as in Table {after}.",
        ),
    )


def _eqlm_test(what: str, test: int, descents: int = 0) -> Work:
    return eqlm(what, (("test episodes", test),), test, descents)


CATALOGUE: dict[str, Entry] = {
    e.id: e
    for e in (
        _search(
            "4.3",
            "Table 4.3: hyperparameters TPE chooses on the shaped state, both losses",
            ("ch4-shaped-area.toml", "ch4-shaped-reward.toml"),
            (AREA, 1.0),
            10,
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
            (RAW_AREA, RAW_REWARD),
            8,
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
                tuple(
                    dqn(
                        f"lander sweep studies/specs/kdemo-grid.toml, k_demo = {k}",
                        8,
                        6000,
                        5000,
                        KDEMO,
                    )
                    for k in (0, 26, 52, 78, 104)
                ),
                tuple(dqn(f"kdemo-grid.toml, k_demo = {k}", 8, 2500, 5000, KDEMO) for k in (0, 26)),
                tuple(dqn(f"kdemo-grid.toml, k_demo = {k}", 2, 3, 5, KDEMO) for k in (0, 26)),
            ),
            {"k_demo = 0": RULES["last-100"], "k_demo = 26": RULES["last-100"]},
            after=("5.2",),
            notes=(
                "Needs the raw-state demonstration file (lander demos --state raw).",
                "Table 5.3 gives the reward-optimised set with k + k_demo = 104; "
                "kdemo-grid.toml starts from the raw-reward preset.",
            ),
        ),
        Entry(
            "6.2",
            "Table 6.2: the Pareto front of the 8 x 8 x 8 EQLM grid",
            _scales(
                (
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
                    dqn(
                        "pretraining preset, disturbed, with demonstrations",
                        4,
                        1000,
                        0,
                        PRETRAIN,
                        371,
                    ),
                    eqlm(
                        "eqlm-grid.toml cells (4 pretraining x 2 inits x 4 seeds)",
                        (("cells", 32), ("EQLM episodes", 250), ("test episodes", 500)),
                        32 * 750,
                    ),
                ),
                (
                    fixed(
                        "lander sweep studies/specs/eqlm-grid-reduced.toml",
                        (("cells", 8), ("test episodes", 2)),
                        15,
                    ),
                ),
            ),
            {"": RULES["pareto"]},
            after=("5.2",),
            notes=(
                "Pretraining needs the raw-state demonstration file (lander demos --state raw).",
            ),
            in_sequence=True,
        ),
        Entry(
            "6.3",
            "Table 6.3: the Pareto front of more update seeds of the chosen pair",
            _scales(
                (
                    eqlm(
                        "lander sweep eqlm-grid.toml --refine P,I --extra-seeds 32",
                        (("seeds", 32), ("EQLM episodes", 500), ("test episodes", 500)),
                        32 * 1000,
                    ),
                ),
                (
                    eqlm(
                        "eqlm-grid.toml --refine P,I --extra-seeds 8",
                        (("seeds", 8), ("EQLM episodes", 250), ("test episodes", 500)),
                        8 * 750,
                    ),
                ),
                (
                    eqlm(
                        "eqlm-grid-reduced.toml --refine P,I --extra-seeds 1",
                        (("seeds", 1), ("EQLM episodes", 2), ("test episodes", 2)),
                        4,
                    ),
                ),
            ),
            {"": RULES["pareto"]},
            after=("6.2",),
        ),
        Entry(
            "6.4",
            "Table 6.4: the pretrained agent against the chosen EQLM agent",
            _scales(
                (_eqlm_test("pretrained (fixed) and EQLM (online) agents", 5000),),
                (_eqlm_test("pretrained (fixed) and EQLM (online) agents", 5000),),
                (_eqlm_test("pretrained (fixed) and EQLM (online) agents", 5),),
            ),
            {"pretrained": RULES["last-100"], "EQLM updates": RULES["carried"]},
            after=("6.3",),
            notes=("Fresh test episodes, not those the Pareto selection saw.",),
        ),
        Entry(
            "6.5",
            "Table 6.5: EQLM + 10 m optimal descent against open-loop optimal flights",
            _scales(
                (_eqlm_test("EQLM agent + descent; 33 initial states x 100", 5000, 5000 + 33),),
                (_eqlm_test("EQLM agent + descent; 33 initial states x 100", 5000, 5000 + 33),),
                (_eqlm_test("EQLM agent + descent; 2 initial states x 2", 5, 5 + 2),),
            ),
            {
                "EQLM updates + 10 m descent": RULES["carried"],
                "full optimal trajectories": RULES["none"],
            },
            after=("6.3",),
        ),
        Entry(
            "6.7",
            "Table 6.7: offline against online EQLM updates in the changed environment",
            _scales(
                (
                    eqlm(
                        "lander changed-env (N_ep = 64)",
                        (("seeds", 10), ("test episodes", 500)),
                        10 * (64 + 500) + 5000,
                    ),
                ),
                (
                    eqlm(
                        "lander changed-env (N_ep = 64)",
                        (("seeds", 10), ("test episodes", 500)),
                        10 * (64 + 500) + 5000,
                    ),
                ),
                (eqlm("lander changed-env (N_ep = 2)", (("seeds", 1), ("test episodes", 2)), 6),),
            ),
            {"": RULES["carried"]},
            after=("6.3",),
        ),
        Entry(
            "6.8",
            "Table 6.8: the changed environment with the 10 m descent, against open loop",
            _scales(
                (
                    eqlm(
                        "lander changed-env --terminal-descent (N_ep = 64)",
                        (("seeds", 10), ("test episodes", 500)),
                        10 * 564,
                        5000 + 33,
                    ),
                ),
                (
                    eqlm(
                        "lander changed-env --terminal-descent (N_ep = 64)",
                        (("seeds", 10), ("test episodes", 500)),
                        10 * 564,
                        5000 + 33,
                    ),
                ),
                (
                    eqlm(
                        "lander changed-env --terminal-descent (N_ep = 2)",
                        (("seeds", 1), ("test episodes", 2)),
                        4,
                        4,
                    ),
                ),
            ),
            {
                "EQLM updates + 10 m descent": RULES["carried"],
                "full optimal trajectories": RULES["none"],
            },
            after=("6.3",),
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
            notes=("The thesis does not say over how many updates; we time 500 (Figure 6.11).",),
        ),
        Entry(
            "6.10",
            "Figure 6.10: output-weight change, EQLM against RMSprop (compared in words)",
            _scales(
                (fixed("weight-change runs", (("runs", 8), ("updates", 100)), 60),),
                (fixed("weight-change runs", (("runs", 8), ("updates", 100)), 60),),
                (fixed("weight-change runs", (("runs", 2), ("updates", 10)), 8),),
            ),
            {"": RULES["none"]},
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
                (dqn("appendix-a.toml", 16, 1200, 5000, APPENDIX_A, 500),),
                (dqn("appendix-a.toml", 2, 3, 5, APPENDIX_A, 500),),
            ),
            {"": RULES["last-100"]},
            notes=(
                "The thesis gives no hyperparameters for this agent; the spec uses raw-reward.",
            ),
        ),
    )
}


__all__ = ["CATALOGUE", "SCALES", "Entry", "Scale"]
