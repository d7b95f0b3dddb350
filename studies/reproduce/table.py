"""Our numbers beside the thesis's, row by row, as markdown, with their provenance.

:func:`comparison_markdown` is pure: it formats what it is given and measures nothing.
Each metric of each thesis column gets the thesis's row and then one row per variant of
ours (e.g. the best seed and all seeds pooled); a check column flags a difference beyond
the spread: our mean outside the thesis's min-max, or the thesis's mean outside our 95 %
interval over seeds when we give one. :func:`figure_markdown` does the same for a figure
without numbers: the thesis's statement, our numbers, and each of its claims checked.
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


def _verdict(ours: Measured, thesis: Mapping[str, float]) -> str:
    """What the check column says for one row of ours."""
    mean = ours.values.get("mean")
    if mean is None:
        return ""
    if ours.ci is not None and "mean" in thesis:
        low, high = ours.ci
        if not low <= thesis["mean"] <= high:
            return "thesis mean outside our 95% CI"
    if "min" in thesis and "max" in thesis and not thesis["min"] <= mean <= thesis["max"]:
        return "our mean outside thesis min-max"
    return ""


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


def _grid(groups: Sequence[_Group], statistics: Sequence[str], with_column: bool) -> list[str]:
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
            rows.append([m.label, *cells, _verdict(m, g.thesis or {})])
        lines += _rows(lead, rows)
    return lines


def _text_grid(
    thesis_rows: Sequence[ThesisRow], ours: Sequence[Measured], with_column: bool
) -> list[str]:
    """The numbers of the thesis's prose: one value per row, ``quantity, statistic``."""
    head = [*(["agent"] if with_column else []), "quantity", "source", "value"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    groups: dict[tuple[str, str, str], list[list[str]]] = {}
    for r in thesis_rows:
        source = f"thesis (§{r.where})" if r.where else "thesis"
        groups.setdefault((r.column, r.metric, r.statistic), []).append(
            [source, format_thesis(r.value)]
        )
    for m in ours:
        for statistic, value in m.values.items():
            groups.setdefault((m.column, m.metric, statistic), []).append(
                [m.label, format_value(value)]
            )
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
) -> str:
    """The markdown section of one table: heading, the grid of the table's numbers, a grid
    of the numbers the thesis states in its text (when it does), notes, the provenance.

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
    )
    if table.text:
        lines += ["", "Stated in the thesis's text:", ""]
        lines += _text_grid(table.text, in_text, with_column)
    if notes:
        lines += ["", "Notes:", "", *(f"- {note}" for note in notes)]
    lines += _provenance_lines(provenance)
    return "\n".join(lines) + "\n"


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
    "MISSING",
    "Claim",
    "FigureComparison",
    "Measured",
    "Provenance",
    "comparison_markdown",
    "figure_markdown",
    "format_thesis",
    "format_value",
    "scale_suffix",
]
