"""The summary of a reproduction document: one row per result, read from its sections.

``lander reproduce --summary FILE`` reads the sections that ``lander reproduce ID`` wrote
into FILE (``## Table ID ...`` and ``## Figure ID ...``, as in REPRODUCTION.md), and writes
one table at the top of FILE, between :data:`BEGIN` and :data:`END`: per result, its scale,
a verdict computed from the numbers in its section, and the class of the cause of its
differences, which a person decides and :data:`CAUSES_FILE` records.

The verdict uses the numbers, not a section's check column (sections written by older
commands have another one): every row of ours whose thesis row in the same group has a
number of the same statistic gives a ratio; the verdict counts those within
:data:`~studies.reproduce.table.RATIO_BAND` and names the largest gap. A front is read
from its "fronts compared" grid (best and worst member), a figure from its claims.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from studies.reproduce.table import RATIO_BAND, format_value

BEGIN = "<!-- summary: written by `lander reproduce --summary`; edit causes.toml, not this -->"
END = "<!-- /summary -->"
CAUSES_FILE = Path(__file__).with_name("causes.toml")
CLASSES = ("scale", "definition", "defect", "hardware", "not understood yet", "none")
"""The classes a cause may have: a smaller budget than the thesis's; a definition the
thesis leaves open or that we read otherwise; a defect of ours; other hardware (a timing);
a cause not found yet; nothing to explain."""

_HEADING = re.compile(r"^## (Table|Figure) (\S+) \(thesis §[^)]*\)(?:, (\w+) scale)?\s*$")
_NUMBER = re.compile(r"^-?\d+(?:\.\d+)?(?:e[-+]?\d+)?$")


class SummaryError(ValueError):
    """The document or the causes file cannot be summarised; the message says where."""


@dataclass
class Gap:
    """One comparable number: ours over the thesis's."""

    ratio: float
    what: str

    @property
    def size(self) -> float:
        """How far from 1, either way (a factor >= 1; infinite where one side is 0)."""
        if self.ratio <= 0 or not math.isfinite(self.ratio):
            return math.inf
        return max(self.ratio, 1 / self.ratio)


@dataclass
class Section:
    """What the summary needs of one section."""

    kind: str
    result_id: str
    scale: str
    gaps: list[Gap] = field(default_factory=list)
    claims: list[bool] = field(default_factory=list)

    def verdict(self) -> str:
        """``within x1.5 on all 12 numbers``, ``5 of 12 within x1.5; largest gap x9.1
        (...)``, ``3 of 4 claims hold``, or that nothing could be compared."""
        if self.claims:
            return f"{sum(self.claims)} of {len(self.claims)} claims hold"
        if not self.gaps:
            return "no number of ours beside one of the thesis's"
        near = [g for g in self.gaps if g.size <= RATIO_BAND]
        n = len(self.gaps)
        if len(near) == n:
            return f"within x{RATIO_BAND:g} on all {n} numbers"
        worst = max(self.gaps, key=lambda g: g.size)
        shown = "x inf" if math.isinf(worst.ratio) else f"x{format_value(worst.ratio)}"
        return (
            f"{len(near)} of {n} numbers within x{RATIO_BAND:g}; largest gap {shown} ({worst.what})"
        )


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _value(cell: str) -> float | None:
    cell = cell.replace("×10^{", "e").replace("}", "")
    return float(cell) if _NUMBER.match(cell) else None


def _grid_gaps(lines: list[str], section: Section) -> None:
    """The gaps of one markdown grid (a table of ours beside the thesis's)."""
    head = _cells(lines[0])
    if "source" not in head:
        return
    src = head.index("source")
    if head[:2] == ["objective", "source"]:  # the fronts compared: best and worst
        thesis: list[str] = []
        for line in lines[2:]:
            row = _cells(line)
            if row[1] == "thesis":
                thesis = row
            elif row[1] == "ours" and thesis:
                for k, name in ((3, "best"), (4, "worst")):
                    a, b = _value(row[k]), _value(thesis[k])
                    if a is not None and b:
                        section.gaps.append(Gap(a / b, f"front's {name}, {thesis[0]}"))
        return
    stats = head[src + 1 :]
    group: tuple[str, ...] = ()
    theirs: dict[str, float] = {}
    for line in lines[2:]:
        row = _cells(line)
        lead = tuple(row[:src])
        if any(lead):
            group, theirs = tuple(c or g for c, g in zip(lead, group or lead, strict=True)), {}
        source = row[src]
        values = dict(zip(stats, row[src + 1 :], strict=False))
        if source.startswith("thesis"):
            theirs = {k: v for k, v in ((s, _value(c)) for s, c in values.items()) if v is not None}
            continue
        if not source.startswith("ours"):
            continue
        for statistic in ("mean", "value"):
            mine = _value(values.get(statistic, ""))
            if mine is not None and statistic in theirs and theirs[statistic] != 0:
                what = ", ".join(c for c in (*group, source) if c)
                section.gaps.append(Gap(mine / theirs[statistic], what))
            elif mine is not None and theirs.get(statistic) == 0:
                section.gaps.append(Gap(math.inf if mine else 1.0, ", ".join((*group, source))))


def parse_sections(text: str) -> list[Section]:
    """Every section of a reproduction document, in order, with its comparable numbers."""
    sections: list[Section] = []
    grid: list[str] = []
    in_claims = False

    def flush() -> None:
        nonlocal in_claims
        if grid and sections:
            if in_claims:
                for line in grid[2:]:
                    verdicts = [c for c in _cells(line)[1:] if c.startswith(("yes:", "no:"))]
                    sections[-1].claims += [c.startswith("yes") for c in verdicts]
            else:
                _grid_gaps(grid, sections[-1])
        if grid:
            in_claims = False
        grid.clear()

    for line in text.splitlines():
        found = _HEADING.match(line)
        if found:
            flush()
            kind, result_id, scale = found.groups()
            sections.append(Section(kind.lower(), result_id, scale or "full"))
            in_claims = False
            continue
        if line.startswith("|"):
            grid.append(line)
            continue
        flush()
        if line.startswith("Claim by claim"):
            in_claims = True
    flush()
    return sections


@dataclass(frozen=True)
class Cause:
    """The class of a result's differences and the cause in a few words."""

    kind: str
    why: str


def load_causes(path: Path = CAUSES_FILE) -> dict[str, Cause]:
    """The causes file: ``[ID]`` tables with ``class`` (one of :data:`CLASSES`) and
    ``why``."""
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise SummaryError(f"{path}: {exc}") from None
    causes = {}
    for result_id, entry in data.items():
        kind = entry.get("class")
        if kind not in CLASSES:
            raise SummaryError(
                f"{path}: [{result_id}] class = {kind!r}; allowed: {', '.join(CLASSES)}"
            )
        causes[result_id] = Cause(kind, str(entry.get("why", "")))
    return causes


def _sort_key(result_id: str) -> tuple[int, ...]:
    head, _, tail = result_id.partition(".")
    return (ord(head) if not head.isdigit() else int(head), int(tail or 0))


def summary_markdown(text: str, causes: dict[str, Cause]) -> str:
    """The summary table of a document's sections (one row per result, by ID)."""
    sections = {s.result_id: s for s in parse_sections(text)}
    if not sections:
        raise SummaryError("no '## Table ID (thesis §...)' section to summarise")
    lines = [
        "| ID | scale | verdict (ours over the thesis's) | cause of the differences |",
        "|---|---|---|---|",
    ]
    for result_id in sorted(sections, key=_sort_key):
        s = sections[result_id]
        cause = causes.get(result_id)
        said = f"{cause.kind}: {cause.why}" if cause else "not classified yet"
        lines.append(f"| {result_id} | {s.scale} | {s.verdict()} | {said} |")
    return "\n".join(lines) + "\n"


def write_summary(path: Path, causes_path: Path = CAUSES_FILE) -> str:
    """Put the summary of ``path``'s sections between its markers (after the title line
    when it has none yet); returns the summary. Nothing is written on an error."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise SummaryError(f"{path}: {exc.strerror or exc}") from None
    table = summary_markdown(text, load_causes(causes_path))
    block = f"{BEGIN}\n\n{table}\n{END}"
    if BEGIN in text and END in text:
        before, rest = text.split(BEGIN, 1)
        _, after = rest.split(END, 1)
        new = before + block + after
    else:
        title, _, body = text.partition("\n")
        new = f"{title}\n\n{block}\n{body}"
    temporary = path.with_name(f".{path.name}.summary")
    temporary.write_text(new)
    temporary.replace(path)  # whole or not at all
    return table


__all__ = [
    "BEGIN",
    "CAUSES_FILE",
    "CLASSES",
    "END",
    "Cause",
    "Gap",
    "Section",
    "SummaryError",
    "load_causes",
    "parse_sections",
    "summary_markdown",
    "write_summary",
]
