"""``lander reproduce``: the listing, Table 5.2 at smoke scale, and bad input."""

from __future__ import annotations

import contextlib
import socket
import threading
from collections.abc import Iterator
from http.server import SimpleHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from studies.reproduce.catalogue import CATALOGUE
from studies.reproduce.run import RUNNERS
from studies.reproduce.thesis import thesis_data
from tests.cli.helpers import run_main, tree_state


def _grids(text: str) -> list[list[list[str]]]:
    """The markdown tables of ``text``, each as rows of cells (header first, no rule)."""
    grids: list[list[list[str]]] = []
    current: list[list[str]] = []
    for line in [*text.splitlines(), ""]:
        if line.startswith("|"):
            if not line.startswith("|---"):
                current.append([c.strip() for c in line.strip().strip("|").split("|")])
        elif current:
            grids.append(current)
            current = []
    return grids


def test_with_no_id_it_lists_every_id_and_what_each_needs(
    capsys: pytest.CaptureFixture[str], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    result = run_main(["reproduce"], capsys)
    assert result.code == 0, result.err
    lines = result.out.splitlines()
    starts = [i for i, line in enumerate(lines) if line[:6].strip() in CATALOGUE]
    assert [lines[i][:6].strip() for i in starts] == list(CATALOGUE)
    for i, end in zip(starts, [*starts[1:], len(lines)], strict=True):
        block = [line.strip() for line in lines[i:end]]
        result_id = lines[i][:6].strip()
        for label in ("thesis", "full", "reduced", "smoke"):
            assert any(line.split(" ", 1)[0] == label for line in block), (result_id, label)
    assert tree_state(tmp_path) == {}


def test_a_ray_address_from_the_environment_alone_still_lists(
    capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("RAY_ADDRESS", "127.0.0.1:1")
    result = run_main(["reproduce"], capsys)
    assert result.code == 0, result.err
    assert result.out.startswith("lander reproduce ID [--scale full|reduced|smoke]")


def test_every_listed_id_has_a_runner() -> None:
    assert sorted(RUNNERS) == sorted(CATALOGUE)


def test_table_5_2_at_smoke_scale_has_the_thesis_column_of_the_data(
    capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    out = tmp_path / "reproduce"
    result = run_main(["reproduce", "5.2", "--scale", "smoke", "--out", str(out)], capsys)
    assert result.code == 0, result.err
    written = (out / "table_5.2.md").read_text()
    assert written in result.out
    assert written.startswith("## Table 5.2 (thesis §5.4.2), smoke scale\n")
    assert "- scale: smoke (3 of the 33 initial conditions of §5.4.1)" in written
    grid, text_grid = _grids(written)
    assert grid[0] == ["metric", "source", "mean", "min", "max", "std", "check"]
    table = thesis_data().table("5.2")
    labels = {
        "position error (m)": "position_error_m",
        "velocity error (m/s)": "velocity_error_mps",
    }
    labels["fuel (kg)"] = "fuel_kg"
    metric = ""
    seen: dict[str, int] = {}
    for row in grid[1:]:
        metric = labels[row[0]] if row[0] else metric
        if row[1] == "thesis":
            values = [float(c) for c in row[2:6]]
            assert values == [table.value("", metric, s) for s in table.statistics]
        else:
            assert row[1].startswith("ours")
            assert all(float(c) == float(c) for c in row[2:6])  # four numbers, none missing
            seen[metric] = seen.get(metric, 0) + 1
    assert set(seen) == set(table.metrics)
    assert text_grid[0] == ["quantity", "source", "value", "check"]
    thesis_text = [row for row in text_grid[1:] if row[1].startswith("thesis")]
    assert [float(row[2]) for row in thesis_text] == [r.value for r in table.text]
    # each stated number of ours is checked: its ratio to the thesis's first
    ours_text = [row for row in text_grid[1:] if row[1].startswith("ours")]
    assert ours_text and all(row[3].startswith(("x", "same")) for row in ours_text)


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["reproduce", "9.9"], "argument ID: invalid choice: '9.9' (choose from '4.3', '4.4'"),
        (["reproduce", "5.2", "--scale", "huge"], "argument --scale: invalid choice: 'huge'"),
        (
            ["reproduce", "4.4", "--ray-address", "not-an-address"],
            "--ray-address 'not-an-address': expected HOST:PORT, ray://HOST:PORT, auto or local",
        ),
        (["reproduce", "4.4", "--ray-address", "127.0.0.1:1"], "cannot be reached"),
        (["reproduce", "4.4", "--ray-address", ""], "argument --ray-address: '' is empty"),
        (["reproduce", "5.2", "--out", "a-file"], "a-file exists and is not a folder"),
        (["reproduce", "5.2", "--out", ""], "argument --out: '' is empty; allowed: a path"),
        # refused before the work (5.2 and 6.9 start no Ray: they would run to the end first)
        (["reproduce", "6.9", "--out", "/proc/lander-out"], "--out: /proc/lander-out cannot be"),
        (["reproduce", "5.2", "--out", "/proc/lander-out"], "allowed: a folder you can write"),
        (["reproduce", "--scale", "smoke"], "--scale without an ID; allowed: lander reproduce ID"),
        (["reproduce", "--out", "x"], "--out without an ID"),
        (["reproduce", "--ray-address", "127.0.0.1:1"], "--ray-address without an ID"),
    ],
)
def test_bad_input_is_one_line_and_writes_nothing(
    argv: list[str],
    says: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "a-file").write_text("not a folder\n")
    before = tree_state(tmp_path)
    result = run_main(argv, capsys)
    assert result.code == 2
    assert len(result.error_lines) == 1, result.err
    assert result.error_lines[0].startswith("lander reproduce: error: ")
    assert says in result.error_lines[0]
    assert "Traceback" not in result.err
    assert result.out == ""
    assert tree_state(tmp_path) == before


class _QuietHandler(SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:
        pass


@contextlib.contextmanager
def _server(kind: str) -> Iterator[int]:
    """A local server on a free port that is no Ray: an HTTP one (as Ray's dashboard is),
    or one that accepts connections and never answers."""
    if kind == "http":
        http = ThreadingHTTPServer(("127.0.0.1", 0), _QuietHandler)
        thread = threading.Thread(target=http.serve_forever, daemon=True)
        thread.start()
        try:
            yield http.server_address[1]
        finally:
            http.shutdown()
            http.server_close()
        return
    with socket.socket() as listener:
        listener.bind(("127.0.0.1", 0))
        listener.listen()
        yield listener.getsockname()[1]


@pytest.mark.parametrize(
    ("kind", "says"),
    [("http", "answers, but not as Ray does (gRPC)"), ("silent", "does not answer")],
)
@pytest.mark.parametrize("command", ["reproduce", "sweep"])
def test_an_address_that_is_no_ray_cluster_is_refused_in_seconds(
    kind: str,
    says: str,
    command: str,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Ray would retry such an address for minutes (and a driver wrote its stores first)."""
    monkeypatch.chdir(tmp_path)
    spec = Path(__file__).parent / "specs" / "b-tpe-tiny.toml"
    first = ["reproduce", "4.4"] if command == "reproduce" else ["sweep", str(spec)]
    before = tree_state(tmp_path)
    with _server(kind) as port:
        result = run_main([*first, "--ray-address", f"127.0.0.1:{port}"], capsys)
    assert result.code == 2, result.err
    assert result.error_lines == [
        f"lander {command}: error: --ray-address 127.0.0.1:{port} {says}; allowed: the "
        "address of a Ray cluster's head (`ray start --head` prints it; port 6379 unless "
        "--port said otherwise), not its dashboard's"
    ]
    assert tree_state(tmp_path) == before
