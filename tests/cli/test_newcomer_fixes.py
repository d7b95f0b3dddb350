"""What a newcomer hit trying the CLI from a clean clone: spec errors in pydantic's words,
a mistyped store path that silently created folders, ``export --out t.xlsx`` writing
markdown, and ``pareto --objectives xy_pos`` refused although the help offered it.

Bad input: exit 2, exactly one error line naming the option or spec field, no traceback,
nothing created or changed in the working folder (no case starts Ray: validation first).
"""

from __future__ import annotations

import pickle
import time
from pathlib import Path

import pytest

from studies.errors import StudyError
from studies.stores import default_storage, default_tracking_uri, open_storage, open_tracking
from tests.cli.helpers import run_main, tree_state
from tests.studies.test_pareto import make_store

SPECS = Path(__file__).parent / "specs"
TINY = (SPECS / "b-tpe-tiny.toml").read_text()
GRID = str(SPECS / "b-grid-tiny.toml")
MISSING = "nonexistent/dir"
"""A folder under the test's working folder that does not exist (and must not appear)."""


def _spec(folder: Path, old: str, new: str) -> str:
    """b-tpe-tiny.toml with ``old`` replaced by ``new``, written into ``folder``."""
    assert old in TINY, old
    path = folder / "spec.toml"
    path.write_text(TINY.replace(old, new, 1))
    return str(path)


# (argv with {tmp} for the working folder and {spec:OLD=>NEW} for an edited spec, fragment)
CASES: list[tuple[list[str], str]] = [
    # 1. spec fields, one line each naming the file and the field
    (
        ["sweep", '{spec:seeds = 2=>seeds = "four"}'],
        "spec.toml: seeds: expected a count >= 1 or a list of distinct integers, got 'four'",
    ),
    (["sweep", "{spec:seeds = 2=>seeds = 0}"], "spec.toml: seeds: expected a count >= 1"),
    (["sweep", "{spec:seeds = 2=>seeds = [1, 1]}"], "got [1, 1]"),
    (["sweep", "{spec:seeds = 2=>seeds = true}"], "spec.toml: seeds: expected a count"),
    (["sweep", '{spec:seeds = 2=>seeds = [1, "a"]}'], "got [1, 'a']"),
    (
        ["sweep", '{spec:scenario = "nominal"=>scenario = "venus"}'],
        "spec.toml: env.scenario: 'venus' is unknown; allowed: ['appendix-a', 'changed',",
    ),
    (
        ["sweep", "{spec:episodes = 3=>episodes = -5}"],
        "spec.toml: episodes = -5 is invalid; allowed: greater than or equal to 2",
    ),
    # 2. a store the user names must lie in an existing folder
    (
        ["sweep", "{spec:}", "--storage", "sqlite:///{tmp}/" + MISSING + "/o.db"],
        "--storage sqlite:///{tmp}/"
        + MISSING
        + "/o.db: folder {tmp}/"
        + MISSING
        + " does not exist",
    ),
    (
        ["sweep", "{spec:}", "--storage", "journal:" + MISSING + "/j.log"],
        "--storage journal:" + MISSING + "/j.log: folder " + MISSING + " does not exist",
    ),
    (
        ["sweep", "{spec:}", "--tracking-uri", "sqlite:///{tmp}/" + MISSING + "/m.db"],
        "--tracking-uri sqlite:///{tmp}/" + MISSING + "/m.db: folder {tmp}/" + MISSING,
    ),
    (
        ["sweep", "{spec:}", "--tracking-uri", "file://{tmp}/" + MISSING + "/mlruns"],
        "--tracking-uri file://{tmp}/" + MISSING + "/mlruns: folder {tmp}/" + MISSING,
    ),
    (
        [
            "sweep",
            '{spec:name = "b-tpe-tiny"=>storage = "sqlite:///{tmp}/' + MISSING + '/o.db"'
            '\nname = "b-tpe-tiny"}',
        ],
        "spec.toml: storage sqlite:///{tmp}/" + MISSING + "/o.db: folder {tmp}/" + MISSING,
    ),
    (
        [
            "sweep",
            '{spec:name = "b-tpe-tiny"=>tracking_uri = "sqlite:///{tmp}/'
            + MISSING
            + '/m.db"\nname = "b-tpe-tiny"}',
        ],
        "spec.toml: tracking_uri sqlite:///{tmp}/" + MISSING + "/m.db: folder {tmp}/" + MISSING,
    ),
    (
        ["sweep", GRID, "--tracking-uri", "sqlite:///{tmp}/" + MISSING + "/m.db"],
        "--tracking-uri sqlite:///{tmp}/" + MISSING + "/m.db: folder {tmp}/" + MISSING,
    ),
    # 3. export --out with a suffix that names no format
    (["export", "tiny", "--out", "t.xlsx"], "--out t.xlsx: suffix '.xlsx' is not one of .md,"),
    (["export", "tiny", "--out", "trials"], "--out trials: suffix '(none)'"),
]


def _expand(arg: str, folder: Path) -> str:
    arg = arg.replace("{tmp}", str(folder))
    if arg.startswith("{spec:"):
        edit = arg[len("{spec:") : -1]
        old, _, new = edit.partition("=>")
        return _spec(folder, old, new) if old else _spec(folder, "seeds", "seeds")
    return arg


def _id(case: tuple[list[str], str]) -> str:
    return " ".join(Path(a).name if a.startswith("/") else a for a in case[0])[:70]


@pytest.mark.parametrize(("argv", "fragment"), CASES, ids=[_id(c) for c in CASES])
def test_bad_input_is_one_line_and_creates_nothing(
    argv: list[str],
    fragment: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    argv = [_expand(a, tmp_path) for a in argv]
    before = tree_state(tmp_path)
    t0 = time.monotonic()
    outcome = run_main(argv, capsys)
    assert outcome.code == 2, (outcome.code, outcome.err)
    assert len(outcome.error_lines) == 1, outcome.err
    assert fragment.replace("{tmp}", str(tmp_path)) in outcome.error_lines[0]
    assert "Traceback" not in outcome.err
    assert tree_state(tmp_path) == before
    assert not (tmp_path / "nonexistent").exists()
    assert time.monotonic() - t0 < 30.0


# ------------------------------------------------ 2. stores: who may create a folder


def test_a_users_store_url_into_a_missing_folder_creates_nothing(tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent" / "dir"
    with pytest.raises(StudyError, match=f"folder {missing} does not exist"):
        open_storage(f"sqlite:///{missing}/o.db")
    with pytest.raises(StudyError, match=f"folder {missing} does not exist"):
        open_storage(f"journal:{missing}/j.log")
    with pytest.raises(StudyError, match=f"folder {missing} does not exist"):
        open_tracking(f"sqlite:///{missing}/m.db")
    assert list(tmp_path.iterdir()) == []


def test_the_default_stores_and_make_parents_create_their_folder(tmp_path: Path) -> None:
    root = tmp_path / "new" / "runs"
    url = pickle.loads(pickle.dumps(default_storage(root)))  # as a Ray worker gets it
    open_storage(url)
    open_tracking(default_tracking_uri(root))
    assert sorted(p.name for p in root.iterdir()) == ["mlflow.db", "optuna.db"]
    other = tmp_path / "asked" / "for"
    open_storage(f"sqlite:///{other}/o.db", make_parents=True)
    open_tracking(f"sqlite:///{other}/m.db", make_parents=True)
    assert sorted(p.name for p in other.iterdir()) == ["m.db", "o.db"]


# --------------------------------------------- 4. pareto: the short names of the help


@pytest.fixture(scope="module")
def tracking(tmp_path_factory: pytest.TempPathFactory) -> str:
    uri, _, _ = make_store(tmp_path_factory.mktemp("pareto"))
    return uri


def _pareto(uri: str, objectives: str, capsys: pytest.CaptureFixture[str]) -> str:
    argv = ["pareto", "--experiment", "grid", "--tracking-uri", uri, "--format", "csv"]
    outcome = run_main([*argv, "--objectives", objectives], capsys)
    assert outcome.code == 0, outcome.err
    return outcome.out


def test_pareto_takes_a_bare_short_name_as_its_mean(
    tracking: str, capsys: pytest.CaptureFixture[str]
) -> None:
    bare = _pareto(tracking, "xy_pos,fuel", capsys)
    assert "on the front over mean_xy_position_m, mean_fuel_kg" in bare
    assert bare == _pareto(tracking, "mean_xy_pos,mean_fuel", capsys)
    assert bare != _pareto(tracking, "max_xy_pos,max_fuel", capsys)


def test_pareto_unknown_objective_lists_the_names_users_type(
    tracking: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    argv = ["pareto", "--experiment", "grid", "--tracking-uri", tracking]
    outcome = run_main([*argv, "--objectives", "xy_pos,speed"], capsys)
    assert outcome.code == 2, outcome.err
    assert len(outcome.error_lines) == 1, outcome.err
    line = outcome.error_lines[0]
    assert "--objectives: ['speed'] are not recorded; allowed: ['max_fuel', 'max_xy_pos'," in line
    assert "mean_z_vel" in line
    assert "_position_m" not in line
    assert list(tmp_path.iterdir()) == []


def test_pareto_help_names_every_accepted_form_unbroken(
    capsys: pytest.CaptureFixture[str],
) -> None:
    outcome = run_main(["pareto", "--help"], capsys)
    assert outcome.code == 0
    words = outcome.out.split()
    for name in ("xy_pos,", "xy_vel,", "z_vel,", "STAT_NAME", "mean_NAME);", "max_fuel;"):
        assert name in words, (name, outcome.out)
    assert not [w for w in words if w.endswith("_") or w.startswith("_")], outcome.out


def test_a_reader_that_goes_away_is_not_an_internal_error(tmp_path: Path) -> None:
    """`lander reproduce | head -1`: the closed pipe ends the command quietly."""
    import subprocess
    import sys

    code = "import sys; from cli.main import main; sys.exit(main(['reproduce']))"
    proc = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # the reader is gone before the first line is written
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141, err
    assert "internal error" not in err and "Traceback" not in err, err
