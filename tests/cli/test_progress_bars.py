"""The CLI's progress bars: one per phase, closed when it reaches its total; a
reproduction's stages name their bars."""

from __future__ import annotations

from pathlib import Path

import pytest

from cli.sweep import Bars
from studies.kind import Progress
from studies.reproduce.result import RunContext
from tests.cli.helpers import run_main


def test_a_finished_phase_closes_its_bar_at_once(capsys: pytest.CaptureFixture[str]) -> None:
    bars = Bars()
    bars(Progress("demonstrations", 1, 3, "trajectory"))
    bars(Progress("demonstrations", 3, 3, "trajectory"))
    shown = capsys.readouterr().err
    # closed at 100 %: the line is ended before any set-up that follows logs anything
    assert "demonstrations: 100%" in shown and shown.endswith("\n")
    bars(Progress("demonstrations", 3, 3, "trajectory"))  # a repeated last report
    assert capsys.readouterr().err == ""
    bars(Progress("cells", 0, 4, "cell"))
    assert "cells:   0%" in capsys.readouterr().err
    bars.close()


def test_each_stage_of_a_reproduction_has_its_own_named_bar(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    bars = Bars()
    context = RunContext("smoke", tmp_path, progress=bars)
    search, retrain = context.staged("area search"), context.staged("area chosen trial")
    assert search is not None and retrain is not None
    search(Progress("sweep", 1, 2, "trial", details={"best": "3.5", "running": "1"}))
    retrain(Progress("sweep", 0, 1, "trial"))
    bars.close()
    shown = capsys.readouterr().err
    assert "area search: sweep:  50%" in shown
    assert "area chosen trial: sweep:   0%" in shown  # a new bar, not the search's at 0/1
    assert "running=1" in shown
    assert "best=" not in shown  # a reproduction's columns are scored by different rules


def test_off_a_terminal_a_bar_is_a_few_plain_lines(capsys: pytest.CaptureFixture[str]) -> None:
    """stderr redirected (capsys is no terminal): 50 reports make a line at the start and
    one at the end, not a redraw each, and no carriage returns."""
    bars = Bars()
    for done in range(51):
        bars(Progress("sweep", done, 50, "trial", details={"best": f"{done}"}))
    shown = capsys.readouterr().err
    assert "\r" not in shown
    lines = shown.splitlines()
    assert len(lines) == 2 and shown.endswith("\n"), lines
    assert lines[0].startswith("sweep:   0%") and lines[1].startswith("sweep: 100%")


def test_the_environment_sets_how_often_a_plain_line_comes(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    """LANDER_PROGRESS_EVERY_S=0: a line per report; a value that is no number of seconds is
    refused in one line by the command that would draw the bar."""
    monkeypatch.setenv("LANDER_PROGRESS_EVERY_S", "0")
    bars = Bars()
    for done in range(11):
        bars(Progress("sweep", done, 10, "trial"))
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) >= 11 and any(line.startswith("sweep:  50%") for line in lines), lines
    monkeypatch.setenv("LANDER_PROGRESS_EVERY_S", "soon")
    out = tmp_path / "run"
    result = run_main(
        ["train", "--preset", "untuned", "--episodes", "1", "--out", str(out)], capsys
    )
    assert result.code == 2
    assert result.err.strip().splitlines()[-1] == (
        "lander train: error: LANDER_PROGRESS_EVERY_S='soon'; allowed: a number of seconds >= 0"
    )
    assert not out.exists()  # refused before anything was written
