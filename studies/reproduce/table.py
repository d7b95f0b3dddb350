"""Our numbers beside the thesis's, row by row, as markdown, with their provenance.

:func:`comparison_markdown` is pure: it formats what it is given and measures nothing.
Each metric of each thesis column gets the thesis's row and then one row per variant of
ours (e.g. the best seed and all seeds pooled), and each row of ours a verdict
(:func:`verdict`): the ratio of the means against :data:`RATIO_BAND`, and, for a selected
agent's test episodes beside the thesis's selected agent, a test of the difference of the
means with both sides' std and episode counts; a pooled row, over seeds, gets the ratio
alone. The numbers the thesis states in its text (counts, rates) get one too
(:func:`stated_verdict`), and a Pareto front is compared as a front (:func:`front_grid`:
its size, and its best and worst member per objective). :func:`figure_markdown` does the
same for a figure without numbers: the thesis's statement, our numbers, and each of its
claims checked.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

from studies.reproduce.thesis import (
    METRICS,
    STATISTICS,
    ThesisFigure,
    ThesisRow,
    ThesisTable,
    metric_label,
)

MISSING = "-"
"""What a cell shows where a side gives no number."""


@dataclass(frozen=True)
class Measured:
    """One row of ours: the statistics of one metric for one thesis column."""

    metric: str
    values: Mapping[str, float]
    """Statistic (``mean``, ``min``, ...) -> value."""
    label: str = "ours"
    """What the row is, e.g. ``ours: best seed (3)`` or ``ours: 8 seeds pooled``."""
    column: str = ""
    """The thesis column it compares with (a column the thesis lacks gets its own group)."""
    ci: tuple[float, float] | None = None
    """95 % bootstrap interval of the mean over seeds, where there are seeds."""
    episodes: int | None = None
    """The test episodes behind the statistics when they are one selected agent's, as the
    thesis's rows are (None: pooled over seeds or agents, or not episodes): the difference
    of the means is then tested; a rate's or count's episodes for the same purpose."""

    def __post_init__(self) -> None:
        if self.metric not in METRICS:
            raise ValueError(f"metric {self.metric!r} is unknown; allowed: {sorted(METRICS)}")


@dataclass(frozen=True)
class Provenance:
    """Where a table of ours came from."""

    command: str
    commit: str
    scale: str
    seeds: str
    budget: str
    """What ran, e.g. ``33 initial conditions`` or ``8 seeds x 4000 episodes``."""
    wall_time_s: float
    machine: str
    """The CPU (vendor, family, model, stepping), cores, OS and Python."""
    numerics: str = ""
    """The arithmetic in force (:meth:`lander.numerics.Numerics.describe`): the level, the
    kernels of numpy, torch, MKL and OpenBLAS, and their versions."""
    continued: bool = False
    """The command found work stored by earlier commands, which it read back or went on
    from (so its wall time is not the whole work's)."""


def scale_suffix(scale: str) -> str:
    """What a section's heading adds for its scale: nothing at the thesis's budget, else
    ``, reduced scale`` (so that a smaller run never reads as the thesis's)."""
    return "" if scale == "full" else f", {scale} scale"


def format_value(value: float) -> str:
    """One of our numbers as a table shows it: integers plainly, else 4 significant figures,
    without an exponent from 1e-3 up."""
    if not math.isfinite(value):
        return str(value)
    if value == int(value) and abs(value) < 1e15:
        return str(int(value))
    magnitude = abs(value)
    if magnitude >= 1e4:
        return f"{value:.0f}"
    return f"{value:.4g}" if magnitude >= 1e-3 else f"{value:.3g}"


def format_thesis(value: float) -> str:
    """One of the thesis's numbers, as it printed it (its own digits, no padding)."""
    return str(int(value)) if value == int(value) else f"{value:.10g}"


RATIO_BAND = 1.5
"""A ratio of ours to the thesis's within this factor either way (x0.67-x1.5) reads as
near; outside it the check column says ``outside``."""
Z_CRITICAL = 1.96
"""|z| above it: the two means (or rates) differ at the 5 % level."""


def ratio_text(ours: float, thesis: float) -> str:
    """``x1.32 (within x1.5)``, ``x9.1 (outside x1.5)``; a thesis value of 0 gives the
    difference instead."""
    if thesis == 0:
        return "same (0)" if ours == 0 else f"{format_value(ours)} against 0 (outside)"
    ratio = ours / thesis
    near = 1 / RATIO_BAND <= ratio <= RATIO_BAND
    return f"x{ratio:.3g} ({'within' if near else 'outside'} x{RATIO_BAND:g})"


def _z_text(z: float) -> str:
    word = "differ" if abs(z) > Z_CRITICAL else "agree"
    return f"means {word} (z = {z:.2g})"


def verdict(ours: Measured, thesis: Mapping[str, float], thesis_episodes: int | None) -> str:
    """The check column of one row of ours against the thesis's row of the same metric.

    The ratio of the means (:func:`ratio_text`). Where ours is one selected agent's
    ``episodes`` and the thesis gives its agent's std over ``thesis_episodes``, Welch's
    z of the difference of the means too: z = (ours - thesis) / sqrt(s_o^2 / n_o + s_t^2 /
    n_t), ``differ`` beyond :data:`Z_CRITICAL`. A pooled row gets the ratio alone (the
    thesis's one agent against our spread over seeds is no test), and, where it has an
    interval over seeds, whether the thesis's mean lies in it.
    """
    mean, t_mean = ours.values.get("mean"), thesis.get("mean")
    if mean is None or t_mean is None:
        return ""
    parts = [ratio_text(mean, t_mean)]
    std, t_std = ours.values.get("std"), thesis.get("std")
    n, t_n = ours.episodes, thesis_episodes
    if n and t_n and std is not None and t_std is not None:
        se = math.sqrt(std**2 / n + t_std**2 / t_n)
        if se > 0:
            parts.append(_z_text((mean - t_mean) / se))
    elif ours.ci is not None:
        low, high = ours.ci
        inside = low <= t_mean <= high
        parts.append(f"pooled; thesis mean {'inside' if inside else 'outside'} our 95% CI")
    return "; ".join(parts)


def stated_verdict(
    ours: Measured, statistic: str, thesis: float, thesis_episodes: int | None
) -> str:
    """The check of a number the thesis states in its text: a count's or a rate's ratio,
    and for a rate (in %) over both sides' episodes, the two-proportion z."""
    value = ours.values[statistic]
    parts = [ratio_text(value, thesis)]
    n, t_n = ours.episodes, thesis_episodes
    if statistic == "rate" and n and t_n:
        p_o, p_t = value / 100.0, thesis / 100.0
        pooled = (p_o * n + p_t * t_n) / (n + t_n)
        se = math.sqrt(pooled * (1 - pooled) * (1 / n + 1 / t_n))
        if se > 0:
            z = (p_o - p_t) / se
            word = "differ" if abs(z) > Z_CRITICAL else "agree"
            parts.append(f"rates {word} (z = {z:.2g})")
    return "; ".join(parts)


def test_episodes_of(table: ThesisTable, column: str) -> int | None:
    """The thesis's test episodes behind ``column``'s statistics (None: not stated)."""
    episodes = table.test_episodes
    if isinstance(episodes, dict):
        return episodes.get(column)
    return episodes or None


def _cells(
    values: Mapping[str, float], statistics: Sequence[str], fmt: Callable[[float], str]
) -> list[str]:
    return [fmt(values[s]) if s in values else MISSING for s in statistics]


def _rows(lead: list[str], rows: list[list[str]]) -> list[str]:
    """Markdown lines of one group: ``lead`` (agent, metric) printed on its first row only."""
    return [
        "| " + " | ".join((lead if i == 0 else [""] * len(lead)) + row) + " |"
        for i, row in enumerate(rows)
    ]


@dataclass
class _Group:
    """The rows of one (column, metric): the thesis's (if it has one), then ours."""

    column: str
    metric: str
    thesis: dict[str, float] | None = None
    where: str | None = None
    ours: list[Measured] = field(default_factory=list)


def _groups(thesis_rows: Sequence[ThesisRow], ours: Sequence[Measured]) -> list[_Group]:
    """The groups in the thesis's order, then those only we have, in our order."""
    groups: dict[tuple[str, str], _Group] = {}
    for r in thesis_rows:
        g = groups.setdefault((r.column, r.metric), _Group(r.column, r.metric, {}, r.where))
        assert g.thesis is not None
        g.thesis[r.statistic] = r.value
    for m in ours:
        groups.setdefault((m.column, m.metric), _Group(m.column, m.metric)).ours.append(m)
    return list(groups.values())


def _grid(
    groups: Sequence[_Group],
    statistics: Sequence[str],
    with_column: bool,
    table: ThesisTable,
) -> list[str]:
    head = [*(["agent"] if with_column else []), "metric", "source", *statistics, "check"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for g in groups:
        lead = [g.column, metric_label(g.metric)] if with_column else [metric_label(g.metric)]
        rows: list[list[str]] = []
        if g.thesis is not None:
            source = f"thesis (§{g.where})" if g.where else "thesis"
            rows.append([source, *_cells(g.thesis, statistics, format_thesis), ""])
        for m in g.ours:
            cells = _cells(m.values, statistics, format_value)
            check = verdict(m, g.thesis or {}, test_episodes_of(table, g.column))
            rows.append([m.label, *cells, check])
        lines += _rows(lead, rows)
    return lines


def _text_grid(table: ThesisTable, ours: Sequence[Measured], with_column: bool) -> list[str]:
    """The numbers of the thesis's prose: one value per row, ``quantity, statistic``, each
    of ours checked against the thesis's (:func:`stated_verdict`)."""
    head = [*(["agent"] if with_column else []), "quantity", "source", "value", "check"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups: dict[tuple[str, str, str], list[list[str]]] = {}
    stated: dict[tuple[str, str, str], float] = {}
    key: tuple[str, str, str]
    for r in table.text:
        source = f"thesis (§{r.where})" if r.where else "thesis"
        key = (r.column, r.metric, r.statistic)
        groups.setdefault(key, []).append([source, format_thesis(r.value), ""])
        stated[key] = r.value
    for m in ours:
        for statistic, value in m.values.items():
            key = (m.column, m.metric, statistic)
            check = (
                stated_verdict(m, statistic, stated[key], test_episodes_of(table, m.column))
                if key in stated
                else ""
            )
            groups.setdefault(key, []).append([m.label, format_value(value), check])
    for (column, metric, statistic), rows in groups.items():
        lead = [f"{metric_label(metric)}, {statistic}"]
        lines += _rows([column, *lead] if with_column else lead, rows)
    return lines


def _statistics(
    preferred: Sequence[str], rows: Sequence[ThesisRow], ours: Sequence[Measured]
) -> list[str]:
    """The statistic columns: those in use, ``preferred`` first, then in STATISTICS order."""
    used = {r.statistic for r in rows} | {s for m in ours for s in m.values}
    first = [s for s in preferred if s in used]
    return first + [s for s in STATISTICS if s in used and s not in first]


def comparison_markdown(
    table: ThesisTable,
    ours: Sequence[Measured],
    provenance: Provenance,
    notes: Sequence[str] = (),
    front: str | None = None,
) -> str:
    """The markdown section of one table: heading, the grid of the table's numbers, for a
    table of a Pareto front (``front``: the statistic its objectives are of, ``mean`` or
    ``max``) the fronts compared, a grid of the numbers the thesis states in its text (when
    it does), notes, the provenance.

    Args:
        table: the thesis's table.
        ours: our rows; a metric or column the thesis's table lacks gets its own group,
            one whose (column, metric) is among the table's text rows goes to the text grid.
        provenance: where our numbers came from.
        notes: lines on how ours were made, printed under the grids.
    """
    text_metrics = {(r.column, r.metric) for r in table.text}
    in_text = [m for m in ours if (m.column, m.metric) in text_metrics]
    in_table = [m for m in ours if (m.column, m.metric) not in text_metrics]
    with_column = any(r.column for r in table.rows) or any(m.column for m in ours)
    episodes = table.test_episodes
    if isinstance(episodes, dict):
        tested = "; ".join(f"{c}: {n}" for c, n in episodes.items())
        tested = f"thesis test episodes: {tested}"
    else:
        tested = f"thesis test episodes: {episodes}" if episodes else ""
    heading = f"## Table {table.id} (thesis §{table.section}){scale_suffix(provenance.scale)}"
    lines = [heading, "", table.caption + "."]
    if tested:
        lines += ["", tested]
    lines += [""]
    lines += _grid(
        _groups(table.rows, in_table),
        _statistics(table.statistics, table.rows, in_table),
        with_column,
        table,
    )
    if front is not None:
        lines += ["", f"The fronts compared (each member's {front} per objective):", ""]
        lines += front_grid(table, in_table, front)
    if table.text:
        lines += ["", "Stated in the thesis's text:", ""]
        lines += _text_grid(table, in_text, with_column)
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    lines += _provenance_lines(provenance)
    return "\n".join(lines) + "\n"


FRONT_MEMBER = ("ours", "ours (carried on)")
"""The labels of our rows that are members of our front (one column per member)."""


def front_grid(table: ThesisTable, ours: Sequence[Measured], statistic: str) -> list[str]:
    """Two fronts side by side: per objective, how many members each has, its best
    (lowest) and worst member's ``statistic``, and the ratios of ours to the thesis's."""
    metrics = list(dict.fromkeys(r.metric for r in table.rows))
    head = ["objective", "source", "members", "best", "worst", "check"]
    lines = [_line(head), "|" + "---|" * len(head)]
    for metric in metrics:
        theirs = [r.value for r in table.rows if r.metric == metric and r.statistic == statistic]
        mine = [
            m.values[statistic]
            for m in ours
            if m.metric == metric and m.label in FRONT_MEMBER and statistic in m.values
        ]
        if not theirs or not mine:
            continue
        check = (
            f"best {ratio_text(min(mine), min(theirs))}; worst {ratio_text(max(mine), max(theirs))}"
        )
        lines.append(
            _line(
                [
                    f"{metric_label(metric)}, {statistic}",
                    "thesis",
                    str(len(theirs)),
                    format_thesis(min(theirs)),
                    format_thesis(max(theirs)),
                    "",
                ]
            )
        )
        lines.append(
            _line(
                [
                    "",
                    "ours",
                    str(len(mine)),
                    format_value(min(mine)),
                    format_value(max(mine)),
                    check,
                ]
            )
        )
    return lines


def _provenance_lines(p: Provenance) -> list[str]:
    return [
        "",
        "Provenance:",
        "",
        f"- command: `{p.command}`",
        f"- commit: {p.commit}",
        f"- scale: {p.scale} ({p.budget})",
        f"- seeds: {p.seeds}",
        f"- wall time: {p.wall_time_s:.1f} s"
        + (
            " (this command's; its stores held earlier commands' work, read back or continued)"
            if p.continued
            else ""
        ),
        f"- machine: {p.machine}",
        *([f"- numerics: {p.numerics}"] if p.numerics else []),
    ]


@dataclass(frozen=True)
class Claim:
    """One clause of a figure's statement and what our numbers say of it."""

    clause: str
    """The thesis's words."""
    verdicts: tuple[str, ...]
    """One per setup of ours (:attr:`FigureComparison.setups`), e.g. ``yes: 5.01 vs 0.38``."""


@dataclass(frozen=True)
class FigureComparison:
    """Our side of a figure that has no numbers: a small grid of ours and the claims."""

    head: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]
    """Our numbers, already formatted, one cell per ``head`` entry."""
    setups: tuple[str, ...]
    """The setups the claims were checked in (one verdict column each)."""
    claims: tuple[Claim, ...]

    def __post_init__(self) -> None:
        if any(len(r) != len(self.head) for r in self.rows):
            raise ValueError(f"every row needs {len(self.head)} cells: {list(self.head)}")
        if any(len(c.verdicts) != len(self.setups) for c in self.claims):
            raise ValueError(f"every claim needs one verdict per setup: {list(self.setups)}")


def _line(cells: Sequence[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def figure_markdown(
    figure: ThesisFigure,
    ours: FigureComparison,
    provenance: Provenance,
    notes: Sequence[str] = (),
) -> str:
    """The markdown section of one figure: heading, the thesis's statement, our grid, each
    clause of the statement beside our verdicts, notes, the provenance.
    """
    heading = f"## Figure {figure.id} (thesis §{figure.section}){scale_suffix(provenance.scale)}"
    lines = [heading, "", figure.caption + "."]
    lines += ["", "The thesis gives no numbers; it states:", "", f"> {figure.statement}", ""]
    lines += ["Ours:", "", _line(ours.head), "|" + "---|" * len(ours.head)]
    lines += [_line(r) for r in ours.rows]
    head = ["the thesis says", *(f"ours: {s}" for s in ours.setups)]
    lines += ["", "Claim by claim:", "", _line(head), "|" + "---|" * len(head)]
    lines += [_line([c.clause, *c.verdicts]) for c in ours.claims]
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    lines += _provenance_lines(provenance)
    return "\n".join(lines) + "\n"


__all__ = [
    "FRONT_MEMBER",
    "MISSING",
    "RATIO_BAND",
    "Z_CRITICAL",
    "Claim",
    "FigureComparison",
    "Measured",
    "Provenance",
    "comparison_markdown",
    "figure_markdown",
    "format_thesis",
    "format_value",
    "front_grid",
    "ratio_text",
    "scale_suffix",
    "stated_verdict",
    "test_episodes_of",
    "verdict",
]
