"""REPRODUCTION.md against the project: a section for every result `lander reproduce`
regenerates (or a line saying it has not run yet), and the thesis's numbers in its tables
equal the project's transcription of them (studies/reproduce/thesis_tables.toml), so that
a table edited by hand, or left behind by a change of the transcription, fails here."""

from __future__ import annotations

import re
import tomllib
from pathlib import Path

import pytest

from studies.reproduce.catalogue import CATALOGUE

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "REPRODUCTION.md"
DATA = ROOT / "studies" / "reproduce" / "thesis_tables.toml"
NOT_RUN = "not run beyond smoke scale yet"


def _sections(text: str) -> dict[str, str]:
    """The text of each '## Table ID' / '## Figure ID' section, by ID."""
    found: dict[str, str] = {}
    parts = re.split(r"^## ", text, flags=re.M)
    for part in parts[1:]:
        m = re.match(r"(?:Table|Figure) (\S+) \(thesis §", part)
        if m:
            assert m.group(1) not in found, f"two sections for {m.group(1)}"
            found[m.group(1)] = part
    return found


def _status(text: str) -> dict[str, str]:
    """The 'Where each result stands' table: the state of each ID it names."""
    block = text.split("Where each result stands:", 1)[1].split("\n## ", 1)[0]
    state: dict[str, str] = {}
    for line in block.splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) != 3 or cells[0] in ("ID", "---"):
            continue
        for item in re.split(r",\s*", cells[0]):
            if "-" in item:  # 6.2-6.5
                chapter, lo = item.split("-")[0].split(".")
                hi = item.split("-")[1].split(".")[1]
                state.update({f"{chapter}.{n}": cells[1] for n in range(int(lo), int(hi) + 1)})
            else:
                state[item] = cells[1]
    return state


def _thesis_rows(section: str, width: int) -> list[list[float]]:
    """The numbers of the rows whose source cell is 'thesis', in order (the fronts-compared
    grid of a Pareto table, which summarises them, left out)."""
    rows = []
    in_fronts = False
    for line in section.splitlines():
        if line.startswith("The fronts compared"):
            in_fronts = True
        elif in_fronts and line.strip() and not line.startswith("|"):
            in_fronts = False
        if in_fronts:
            continue
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if "thesis" not in cells:
            continue
        after = cells[cells.index("thesis") + 1 :][:width]
        if len(after) == width and all(re.fullmatch(r"-?[\d.]+(e-?\d+)?", c) for c in after):
            rows.append([float(c) for c in after])
    return rows


TEXT = DOC.read_text()
SECTIONS = _sections(TEXT)
STATUS = _status(TEXT)
TABLES = {t["id"]: t for t in tomllib.loads(DATA.read_text())["table"] if t.get("rows")}


def test_every_result_has_its_section_or_says_it_has_not_run():
    for rid in CATALOGUE:
        assert rid in STATUS, f"{rid} is missing from 'Where each result stands'"
        ran = STATUS[rid] != NOT_RUN
        assert ran == (rid in SECTIONS), (rid, STATUS[rid])
    assert set(SECTIONS) <= set(CATALOGUE)


@pytest.mark.parametrize("rid", sorted(set(SECTIONS) & set(TABLES)))
def test_a_section_s_thesis_numbers_are_the_transcription_s(rid):
    table = TABLES[rid]
    width = len(table["statistics"])
    wanted = [[float(x) for x in row[3 : 3 + width]] for row in table["rows"]]
    shown = _thesis_rows(SECTIONS[rid], width)
    assert shown == wanted, rid  # the numbers as the thesis prints them, not rounded


@pytest.mark.parametrize("rid", sorted(SECTIONS))
def test_a_section_discusses_its_differences(rid):
    assert re.search(
        rf"^### Differences[^\n]*\((Table|Figure) {re.escape(rid)}\b", SECTIONS[rid], re.M
    )
