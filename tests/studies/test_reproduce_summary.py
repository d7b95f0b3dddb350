"""The summary of a reproduction document, on a document written out by hand."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli.main import main
from studies.reproduce.summary import (
    BEGIN,
    END,
    SummaryError,
    load_causes,
    parse_sections,
    summary_markdown,
)

DOCUMENT = """\
# Reproducing

Intro.

## Table 9.1 (thesis §9.2.3), reduced scale

| agent | metric | source | mean | min | max | std | check |
|---|---|---|---|---|---|---|---|
| a | xy-position (m) | thesis | 2.5 | 0.03 | 10.8 | 1.2 |  |
|  |  | ours: seed 1 | 3 | 0.1 | 9 | 1 | old words |
|  |  | ours: 2 seeds pooled | 25 | 0.1 | 99 | 5 |  |
| a | fuel (kg) | thesis | 300 | 254.9 | 408.8 | 18.1 |  |
|  |  | ours: seed 1 | 240 | 250 | 410 | 20 |  |
| b | fuel (kg) | ours | 1 | 1 | 1 | 0 |  |

Stated in the thesis's text:

| agent | quantity | source | value |
|---|---|---|---|
| a | test episodes that reach the ground, count | thesis | 283 |
|  |  | ours: seed 1 | 0 |

## Table 9.2 (thesis §9.3)

| metric | source | mean | check |
|---|---|---|---|
| fuel (kg) | thesis | 100 |  |
|  | ours | 120 |  |

## Figure 9.3 (thesis §9.4)

Claim by claim:

| the thesis says | ours: A | ours: B |
|---|---|---|
| it moves | yes: 5 vs 1 | no: 1 vs 1 |
| it wobbles | yes: a lot | yes: some |
"""


def test_each_section_gives_its_ratios_and_a_verdict() -> None:
    first, second, figure = parse_sections(DOCUMENT)
    assert (first.result_id, first.scale, second.scale) == ("9.1", "reduced", "full")
    # by hand: 3 / 2.5 = 1.2, 25 / 2.5 = 10, 240 / 300 = 0.8, 0 / 283 = 0 (column b has
    # no thesis row)
    assert [round(g.ratio, 6) for g in first.gaps] == [1.2, 10.0, 0.8, 0.0]
    assert first.verdict() == (
        "2 of 4 numbers within x1.5; largest gap x0 (a, test episodes that reach the "
        "ground, count, ours: seed 1)"
    )
    assert second.verdict() == "within x1.5 on all 1 numbers"
    assert figure.verdict() == "3 of 4 claims hold"


def test_the_summary_table_names_every_result_and_its_cause(tmp_path: Path) -> None:
    causes = tmp_path / "causes.toml"
    causes.write_text('["9.1"]\nclass = "scale"\nwhy = "fewer seeds"\n')
    table = summary_markdown(DOCUMENT, load_causes(causes))
    assert table.splitlines()[2:] == [
        "| 9.1 | reduced | 2 of 4 numbers within x1.5; largest gap x0 (a, test episodes "
        "that reach the ground, count, ours: seed 1) | scale: fewer seeds |",
        "| 9.2 | full | within x1.5 on all 1 numbers | not classified yet |",
        "| 9.3 | full | 3 of 4 claims hold | not classified yet |",
    ]
    causes.write_text('["9.1"]\nclass = "bad luck"\n')
    with pytest.raises(SummaryError, match=r"class = 'bad luck'; allowed: scale, definition"):
        load_causes(causes)


def test_the_command_writes_the_summary_into_the_file_once(tmp_path: Path, capsys) -> None:
    doc = tmp_path / "REPRODUCTION.md"
    doc.write_text(DOCUMENT)
    assert main(["reproduce", "--summary", str(doc)]) == 0
    written = doc.read_text()
    assert written.startswith(f"# Reproducing\n\n{BEGIN}\n\n| ID | scale |")
    assert (
        written.count(BEGIN) == 1
        and END in written
        and written.endswith(DOCUMENT.partition("\n")[2])
    )
    assert "| 9.2 | full |" in capsys.readouterr().out
    assert main(["reproduce", "--summary", str(doc)]) == 0  # again: replaced, not added
    assert doc.read_text() == written
    # Bad input: one line, exit 2, nothing written.
    assert main(["reproduce", "6.2", "--summary", str(doc)]) == 2
    assert "--summary with 6.2" in capsys.readouterr().err
    empty = tmp_path / "empty.md"
    empty.write_text("# nothing\n")
    assert main(["reproduce", "--summary", str(empty)]) == 2
    assert "no '## Table ID" in capsys.readouterr().err and empty.read_text() == "# nothing\n"
    assert main(["reproduce", "--summary", str(tmp_path / "missing.md")]) == 2


def test_reproductions_summary_is_what_the_readme_command_writes(tmp_path: Path) -> None:
    import shutil
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    shutil.copy(repo / "REPRODUCTION.md", tmp_path / "REPRODUCTION.md")
    lander = Path(sys.executable).with_name("lander")
    done = subprocess.run(
        [str(lander), "reproduce", "--summary", "REPRODUCTION.md"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 0, done.stderr
    committed = (repo / "REPRODUCTION.md").read_text()
    assert BEGIN in committed, "REPRODUCTION.md has no summary: run the README's command"
    assert (tmp_path / "REPRODUCTION.md").read_text() == committed, (
        "REPRODUCTION.md's summary is stale: run `lander reproduce --summary REPRODUCTION.md`"
    )
