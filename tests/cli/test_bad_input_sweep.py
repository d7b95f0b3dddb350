"""Bad input to ``lander sweep``, ``quickstart``, ``export``, ``changed-env`` and ``ui``.

Each case: exit status 2, exactly one error line on stderr naming the option or spec
field, no traceback, nothing created or changed in the working folder, without waiting
(no case starts Ray or a server: validation comes first).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tests.cli.helpers import SHAPED_DEMOS, run_main, tree_state, write_pickled_demos

# A refusal is immediate; a command that instead waits on an unreachable store (MLflow
# retries for minutes) is stopped here and fails, rather than passing late.
pytestmark = pytest.mark.timeout(120)

SPECS = Path(__file__).parent / "specs"
TPE = str(SPECS / "b-tpe-tiny.toml")
GRID = str(SPECS / "b-grid-tiny.toml")
MALFORMED = str(SPECS / "b-malformed.toml")
UNKNOWN_FIELD = str(SPECS / "b-unknown-field.toml")
CHANGED = ["changed-env", GRID, "--pretrain", "0", "--init", "0", "--out", "out"]

CASES: list[tuple[list[str], str]] = [
    # sweep / quickstart: trial counts
    (["sweep", TPE, "--n-trials", "-1"], "--n-trials"),
    (["sweep", TPE, "--n-trials", "0"], "--n-trials"),
    (["sweep", TPE, "--n-trials", "many"], "--n-trials"),
    (["quickstart", "--n-trials", "0"], "--n-trials"),
    # stores and Ray
    (["sweep", TPE, "--tracking-uri", "bogus://x"], "unknown scheme 'bogus'"),
    (["quickstart", "--tracking-uri", "bogus://x"], "--tracking-uri"),
    (["sweep", TPE, "--tracking-uri", "http://127.0.0.1:9"], "127.0.0.1:9"),
    (["sweep", TPE, "--storage", "foo://x"], "--storage 'foo://x': unknown scheme 'foo'"),
    (["sweep", TPE, "--storage", "postgresql://u:secret@127.0.0.1:9/db"], "127.0.0.1:9"),
    (["sweep", TPE, "--storage", "journal:"], "--storage"),
    (["sweep", TPE, "--root", TPE], "exists and is not a folder; allowed: a folder"),
    (["sweep", TPE, "--ray-address", "127.0.0.1:9"], "--ray-address 127.0.0.1:9"),
    (["sweep", TPE, "--ray-address", "nohost"], "--ray-address"),
    (["sweep", GRID, "--ray-address", "127.0.0.1:9"], "--ray-address"),
    (["sweep", GRID, "--tracking-uri", "bogus://x"], "unknown scheme 'bogus'"),
    (["sweep", GRID, "--tracking-uri", "http://127.0.0.1:9"], "127.0.0.1:9"),
    # spec files
    (["sweep", MALFORMED], "b-malformed.toml: not valid TOML"),
    # fields that would be ignored
    (
        ["sweep", str(SPECS / "b-tpe-and-grid.toml")],
        "a spec takes a [grid] (kind = 'grid') or a [search_space]",
    ),
    (["sweep", "nope.toml"], "nope.toml: no such spec file"),
    (["sweep", str(SPECS)], "specs: is a folder; allowed: a spec file (.toml)"),
    (["sweep", "/dev/null"], "/dev/null: not a regular file; allowed: a spec file (.toml)"),
    (["sweep", UNKNOWN_FIELD], "b-unknown-field.toml: bogus_field"),
    # every value a trial can draw is checked before a study exists, not only the first
    (
        ["sweep", str(SPECS / "b-tpe-bad-high.toml")],
        "search_space.gamma = 1.5 is invalid; allowed: a number in [0, 1]",
    ),
    (
        ["sweep", str(SPECS / "b-grid-kind-bad-value.toml")],
        "grid.gamma = 1.5 is invalid; allowed: a number in [0, 1]",
    ),
    (["sweep", str(SPECS / "b-grid-bad-override.toml")], "pretrain.overrides: lr = -1.0"),
    (["sweep", str(SPECS / "b-grid-bad-env.toml")], "pretrain.env_overrides: observation"),
    # k_demo > 0 draws from a demonstration file the spec must name
    (
        ["sweep", str(SPECS / "b-grid-kdemo-no-demos.toml")],
        "grid.k_demo: the value 26 gives k_demo = 26, which draws from a demonstration file",
    ),
    (
        ["sweep", str(SPECS / "b-grid-pretrain-no-demos.toml")],
        "pretrain: k_demo = 8 (preset 'pretraining') draws from a demonstration file",
    ),
    # grid-only options
    (["sweep", GRID, "--refine", "a,b"], "--refine"),
    (["sweep", GRID, "--refine", "1"], "--refine"),
    (["sweep", GRID, "--refine", "2,0"], "--refine 2,0"),
    (["sweep", GRID, "--refine", "0,2"], "init in 0..1"),
    (["sweep", GRID, "--refine", "1,1", "--extra-seeds", "0"], "--extra-seeds"),
    (["sweep", GRID, "--extra-seeds", "2"], "--extra-seeds: needs --refine"),
    (["sweep", GRID, "--n-trials", "3"], "--n-trials: not used by an eqlm-grid spec"),
    (["sweep", GRID, "--storage", "sqlite:////tmp/x.db"], "--storage: not used"),
    (["sweep", TPE, "--refine", "1,1"], "only for an eqlm-grid spec"),
    (["sweep", TPE, "--refine", "1,1", "--extra-seeds", "2"], "only for an eqlm-grid spec"),
    # export
    (["export", "nope"], "--root: storage sqlite:"),
    (["export", "nope", "--storage", "journal:missing.log"], "no such journal file"),
    (["export", "nope", "--out", "."], "--out"),
    (["export", "nope", "--plot", "."], "--plot"),
    (["export", "nope", "--format", "xls"], "--format"),
    # ui
    (["ui", "--port", "0"], "--port"),
    (["ui", "--port", "70000"], "--port"),
    (["ui", "--port", "x"], "--port"),
    (["ui", "--workers", "0"], "--workers"),
    (["ui"], "no such database file"),
    (["ui", "--tracking-uri", "bogus://x"], "unknown scheme 'bogus'"),
    (["ui", "--tracking-uri", "http://127.0.0.1:9"], "127.0.0.1:9"),
    # changed-env
    ([*CHANGED, "--pretrain", "2"], "--pretrain 2"),
    ([*CHANGED, "--pretrain", "-1"], "--pretrain"),
    ([*CHANGED, "--init", "2"], "--init 2"),
    ([*CHANGED, "--seeds", "0"], "--seeds"),
    ([*CHANGED, "--max-exponent", "0"], "--max-exponent"),
    ([*CHANGED, "--test-episodes", "-1"], "--test-episodes"),
    ([*CHANGED, "--test-episodes", "0"], "--test-episodes"),
    ([*CHANGED, "--out", GRID], "--out"),
    (CHANGED, "--root: tracking URI sqlite:"),
    ([*CHANGED, "--tracking-uri", "bogus://x"], "--tracking-uri: tracking URI 'bogus://x'"),
    (
        ["changed-env", TPE, "--pretrain", "0", "--init", "0", "--out", "o"],
        "needs an eqlm-grid spec",
    ),
    (["changed-env", "nope.toml", "--pretrain", "0", "--init", "0", "--out", "o"], "nope.toml"),
]


def _id(case: tuple[list[str], str]) -> str:
    argv = [Path(a).name if a.startswith("/") else a for a in case[0]]
    return " ".join(argv)


def _check(argv: list[str], fragment: str, folder: Path, capsys: pytest.CaptureFixture[str]) -> str:
    before = tree_state(folder)
    outcome = run_main(argv, capsys)
    assert outcome.code == 2, (outcome.code, outcome.err)
    assert len(outcome.error_lines) == 1, outcome.err
    assert fragment in outcome.error_lines[0], outcome.error_lines
    assert "Traceback" not in outcome.err
    assert tree_state(folder) == before
    return outcome.error_lines[0]


@pytest.mark.parametrize(("argv", "fragment"), CASES, ids=[_id(c) for c in CASES])
def test_bad_input_is_one_line_and_changes_nothing(
    argv: list[str],
    fragment: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    line = _check(argv, fragment, tmp_path, capsys)
    assert "secret" not in line  # a password is never shown


def test_export_of_an_unknown_study_lists_the_studies(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import optuna

    monkeypatch.chdir(tmp_path)
    url = f"sqlite:///{tmp_path / 'runs' / 'optuna.db'}"
    (tmp_path / "runs").mkdir()
    optuna.create_study(study_name="alpha", storage=url)
    optuna.create_study(study_name="beta", storage=url)
    line = _check(["export", "nope"], "study 'nope' is not in", tmp_path, capsys)
    assert line.endswith("studies there: alpha, beta")


def test_a_bad_ray_address_from_the_environment_is_named_as_such(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    spec = str(SPECS / "b-tpe-tiny.toml")
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    line = _check(["sweep", spec], "RAY_ADDRESS 127.0.0.1:1 cannot be reached", tmp_path, capsys)
    assert "--ray-address" not in line


@pytest.mark.parametrize(
    ("spec_body", "fragment"),
    [
        (  # a raw-state study given a shaped-state file: every trial would fail
            'kind = "grid"\n[env]\noverrides = { observation = "raw" }\n',
            "observations are 'shaped' with 5 components, the environment's are 'raw' with 7",
        ),
        (  # chapter 5's action table (10.6 kN lateral) against the file's 11 kN
            'kind = "grid"\n[env]\nscenario = "demonstrations"\n',
            "its action table (27 actions",
        ),
        (  # the file fits the first grid point, not the second thrust
            'kind = "grid"\n[env]\noverrides = { tmax_xy_n = 5000.0 }\n',
            "grid.env.tmax_xy_n = 11000.0: ",
        ),
        (
            'kind = "pbt"\n[env]\noverrides = { observation = "raw" }\n'
            "[pbt]\npopulation = 2\ninterval_episodes = 1\n"
            '[search_space]\nlr = { type = "float", low = 1e-4, high = 1e-3, log = true }\n',
            "observations are 'shaped' with 5 components",
        ),
    ],
    ids=["observation", "action-table", "grid-thrust", "pbt"],
)
def test_a_demonstration_file_that_does_not_fit_is_refused_before_work(
    spec_body: str,
    fragment: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    head = f'name = "misfit"\nseeds = 1\nepisodes = 2\ndemos = "{SHAPED_DEMOS}"\n'
    agent = '[agent]\npreset = "reward-optimised"\n'
    grid = "[grid]\nk_demo = [0, 26]\nbatch_size = [78]\n" if '"grid"' in spec_body else ""
    if "tmax_xy_n" in spec_body:
        grid += '"env.tmax_xy_n" = [5000.0, 11000.0]\n'
    if not grid:  # the population draws 26 demonstrations per minibatch
        agent += "overrides = { k_demo = 26, batch_size = 78 }\n"
    (tmp_path / "misfit.toml").write_text(head + spec_body.replace("[env]", agent + "[env]") + grid)
    _check(["sweep", "misfit.toml"], fragment, tmp_path, capsys)


@pytest.mark.parametrize(
    ("demos", "fragment"),
    [
        ("missing.npz", "demonstration file 'missing.npz' does not exist (make one with"),
        ("afolder", "demonstration file 'afolder' is a folder"),
        ("pickled.npz", "pickled.npz: not a demonstration file (it holds pickled objects"),
        (
            "partial.npz",
            "partial.npz: not a demonstration file (no obs, reward, next_obs, terminated,",
        ),
    ],
    ids=["missing", "folder", "pickled", "partial"],
)
def test_a_demos_path_that_is_not_a_demonstration_file_is_named(
    demos: str,
    fragment: str,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    (tmp_path / "afolder").mkdir()
    write_pickled_demos(tmp_path / "pickled.npz")
    np.savez(tmp_path / "partial.npz", action=np.zeros(3))
    (tmp_path / "bad.toml").write_text(
        f'name = "bad"\nkind = "grid"\nseeds = 1\nepisodes = 2\ndemos = "{demos}"\n'
        '[agent]\npreset = "reward-optimised"\n[grid]\nk_demo = [26]\nbatch_size = [78]\n'
    )
    _check(["sweep", "bad.toml"], f"demos = {demos!r}: {fragment}", tmp_path, capsys)
