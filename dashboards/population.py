"""The report's population sections: schedules and lineage of a PBT study's members.

Read from the members' parent runs only (:mod:`lander.vocabulary` names what they hold): each
member's schedule artifact (the hyperparameters its final weights trained with, stretch by
stretch, and which member trained each stretch), its lineage (artifact and tag), its loss,
and its ``pbt_cloned_from`` history (every clone it made, at the episode count it made
it, also those whose weights a later clone replaced). An
experiment without schedules (a TPE study, a grid) has no such sections.
"""

from __future__ import annotations

import json
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from dashboards.figures import save_png
from dashboards.page import figure_section, link, run_url, section, table_html
from lander.vocabulary import (
    CLONED_FROM_METRIC,
    LINEAGE_FILE,
    LOSS,
    PARAM_PREFIX,
    RUN_TRIAL,
    SCHEDULE_FILE,
    TAG_INTERRUPTED,
    TAG_KIND,
    TAG_LINEAGE,
    TAG_TRIAL,
)

SCHEDULES = "pbt_schedules"
LINEAGE = "pbt_lineage"


@dataclass
class Member:
    """One member as its parent run recorded it."""

    member: int
    run_id: str
    status: str
    loss: float | None
    schedule: list[dict[str, Any]]
    clones: list[tuple[int, int]]
    """(episode count, donor) of every clone the member made, in order."""
    lineage: str
    final: dict[str, str]
    """The hyperparameters it ended with."""
    episodes: int


@dataclass
class Population:
    members: list[Member]
    """Best (lowest loss) first; unfinished members last."""
    episodes: int


def read_population(client: Any, experiment_id: str) -> Population | None:
    """The members of a population study (None: the experiment holds no schedules)."""
    query = f"tags.`{TAG_KIND}` = '{RUN_TRIAL}'"
    members = []
    events: dict[tuple[int, int], int] = {}
    for run in client.search_runs([experiment_id], query, max_results=50_000):
        if run.data.tags.get(TAG_INTERRUPTED) == "true":
            continue
        if SCHEDULE_FILE not in {a.path for a in client.list_artifacts(run.info.run_id)}:
            continue
        with tempfile.TemporaryDirectory() as tmp:
            schedule, lineage = (
                json.loads(Path(client.download_artifacts(run.info.run_id, name, tmp)).read_text())
                for name in (SCHEDULE_FILE, LINEAGE_FILE)
            )
        member = int(run.data.tags[TAG_TRIAL])
        history = client.get_metric_history(run.info.run_id, CLONED_FROM_METRIC)
        for m in sorted(history, key=lambda m: m.timestamp):  # a rerun's clone replaces
            events[(int(m.step), member)] = int(m.value)
        for c in lineage:  # the clones its weights descend from (some by other members)
            events.setdefault((int(c["at_episodes"]), int(c["member"])), int(c["donor"]))
        params = run.data.params
        members.append(
            Member(
                member=member,
                run_id=run.info.run_id,
                status=run.info.status,
                loss=run.data.metrics.get(LOSS),
                schedule=schedule,
                clones=[],
                lineage=run.data.tags.get(TAG_LINEAGE, "-"),
                final={
                    k.removeprefix(PARAM_PREFIX): v
                    for k, v in params.items()
                    if k.startswith(PARAM_PREFIX)
                },
                episodes=int(params.get("episodes", 0)),
            )
        )
    if not members:
        return None
    for m in members:
        m.clones = sorted((at, donor) for (at, who), donor in events.items() if who == m.member)
    members.sort(key=lambda m: (m.loss is None, m.loss or 0.0, m.member))
    starts = [int(s["from_episodes"]) + 1 for m in members for s in m.schedule]
    return Population(members, max([m.episodes for m in members] + starts))


def schedules_figure(pop: Population) -> Figure:
    """Each perturbed hyperparameter against episodes, one step line per member (the
    schedule its final weights followed; the best member drawn thickest)."""
    names = sorted({k for m in pop.members for s in m.schedule for k in s["params"]})
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 2.4 * len(names) + 0.6), squeeze=False)
    colours = plt.get_cmap("viridis")
    for row, name in enumerate(names):
        ax = axes[row, 0]
        for rank, m in enumerate(pop.members):
            xs, ys = [], []
            for s in m.schedule:
                xs.append(int(s["from_episodes"]))
                ys.append(s["params"].get(name))
            if not xs or not all(isinstance(y, int | float) for y in ys):
                continue
            xs.append(pop.episodes)
            ys.append(ys[-1])
            colour = colours(rank / max(len(pop.members) - 1, 1) * 0.85)
            ax.step(
                xs,
                ys,
                where="post",
                lw=3.0 if rank == 0 else 1.2,
                color=colour,
                label=f"member {m.member}",
            )
        values = [
            y
            for m in pop.members
            for s in m.schedule
            if isinstance(y := s["params"].get(name), int | float)
        ]
        if values and min(values) > 0 and max(values) / min(values) > 20:
            ax.set_yscale("log")
        ax.set_ylabel(name)
        if row == 0:
            ax.set_title("Schedules: the hyperparameters each member's weights trained with")
            ax.legend(fontsize=8, ncol=min(len(pop.members), 6))
    axes[-1, 0].set_xlabel("episode (of every seed)")
    fig.tight_layout()
    return fig


def lineage_figure(pop: Population) -> Figure:
    """One lane per member over episodes; an arrow from the donor's lane to the member's at
    every clone (exploit) it made."""
    order = sorted(m.member for m in pop.members)
    fig, ax = plt.subplots(figsize=(9, 1.2 + 0.6 * len(order)))
    for m in pop.members:
        ax.plot([0, pop.episodes], [m.member, m.member], color="0.75", lw=6, solid_capstyle="butt")
        text = f"loss {m.loss:.3g}" if m.loss is not None else m.status.lower()
        ax.text(pop.episodes, m.member, f"  {text}", va="center", fontsize=8)
        for at, donor in m.clones:
            ax.annotate(
                "",
                xy=(at, m.member),
                xytext=(at, donor),
                arrowprops={"arrowstyle": "->", "color": "tab:red", "lw": 1.5},
            )
    ax.set_yticks(order, [f"member {i}" for i in order])
    ax.set_xlim(0, pop.episodes * 1.15)
    ax.set_ylim(min(order) - 0.7, max(order) + 0.7)
    ax.set_xlabel("episode (of every seed)")
    ax.set_title("Lineage: each arrow is a clone, from the donor to the member that took its state")
    fig.tight_layout()
    return fig


def population_sections(pop: Population, out: Path, experiment_id: str, ui_url: str) -> list[str]:
    """Draw the figures into ``out`` and return the page's sections (figures, table)."""
    schedules = save_png(schedules_figure(pop), out / f"{SCHEDULES}.png")
    lineage = save_png(lineage_figure(pop), out / f"{LINEAGE}.png")
    clones = sum(len(m.clones) for m in pop.members)
    rows = []
    for m in pop.members:
        rows.append(
            {
                "Member": link(run_url(ui_url, experiment_id, m.run_id), f"member {m.member}"),
                "Loss": m.loss,
                "Lineage": m.lineage,
                "Clones (donor at episode)": ", ".join(f"{d} at {at}" for at, d in m.clones) or "-",
                "Final hyperparameters": ", ".join(
                    f"{k} = {v}" for k, v in sorted(m.final.items())
                ),
            }
        )
    import pandas as pd

    return [
        figure_section(
            SCHEDULES,
            schedules,
            "Population schedules",
            "Each line is one member's schedule: the values its final weights were trained "
            "with from each episode count on (a clone inherits its donor's stretches).",
        ),
        figure_section(
            LINEAGE,
            lineage,
            "Population lineage",
            f"{clones} clones over {len(pop.members)} members; each arrow points from the "
            "donor to the member that took its networks, optimiser and replay memory.",
        ),
        section(
            "pbt_members",
            "Population members",
            [table_html(pd.DataFrame(rows), html_columns=("Member",))],
        ),
    ]


def add_sections(page: str, sections: list[str]) -> str:
    """``page`` with ``sections`` at the end of its body."""
    head, tail = page.rsplit("</body>", 1)
    return head + "\n".join(sections) + "</body>" + tail


__all__ = [
    "LINEAGE",
    "SCHEDULES",
    "Member",
    "Population",
    "add_sections",
    "lineage_figure",
    "population_sections",
    "read_population",
    "schedules_figure",
]
