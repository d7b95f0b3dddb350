"""Make the stored-v11 fixture with the code of commit 866fcf4 (see README.md here).

Usage (from the repository root, with the project's virtual environment)::

    mkdir /tmp/v11 && git archive 866fcf4 | tar -x -C /tmp/v11
    .venv/bin/lander numerics -- .venv/bin/python tests/data/stored_v11/make_fixture.py /tmp/v11

Every ``lander`` command runs the OLD tree (``PYTHONPATH=OLD``, working directory ``OLD``,
so that Ray's workers import it too). The stores are written in
``/tmp/lander_v11_fixture/{tpe,grid}`` (their ``--root``), stopped part-way by SIGKILL of
the driver's process group, and copied here. Each partial store is then finished twice by
the old code in its original folder and once in a relocated copy; the three read-backs must
be equal (the old code is deterministic here, and relocating changes nothing) and become
``expected.json``.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import shutil
import signal
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
PLACE = Path("/tmp/lander_v11_fixture")
SCRATCH = Path("/tmp/lander_v11_scratch")


TEST = HERE.parents[1] / "studies" / "test_stored_v11.py"


def _test_module() -> Any:
    """The test module: its read-back and relocation are what the test compares with."""
    spec = importlib.util.spec_from_file_location("stored_v11_readback", TEST)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


R = _test_module()


def read(case: str, root: Path) -> dict[str, Any]:
    """The test's read-back of the ``case`` store in ``root``, in a fresh process: MLflow
    caches one store per URI in a process, which would go on reading a replaced file."""
    code = (
        "import importlib.util, json, sys; from pathlib import Path; "
        f"s = importlib.util.spec_from_file_location('r', {str(TEST)!r}); "
        "m = importlib.util.module_from_spec(s); s.loader.exec_module(m); "
        f"f = m.read_study if {case!r} == 'tpe' else m.read_grid; "
        f"print(json.dumps(f(Path({str(root)!r}), 'stored-v11-{case}')))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return dict(json.loads(out.stdout.splitlines()[-1]))


def old_lander(old: Path, *args: str) -> list[str]:
    code = "import sys, cli; from cli.main import main; sys.exit(main(sys.argv[1:]))"
    return [sys.executable, "-c", code, *args]


def old_env(old: Path) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = str(old)
    return env


def check_old_code(old: Path) -> None:
    probe = "import cli, studies, agents; print(cli.__file__, studies.__file__, agents.__file__)"
    out = subprocess.run(
        [sys.executable, "-c", probe],
        cwd=old,
        env=old_env(old),
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert all(p.startswith(str(old) + "/") for p in out.split()), out


def run_old(old: Path, *args: str) -> None:
    print("$", *args, flush=True)
    subprocess.run(old_lander(old, *args), cwd=old, env=old_env(old), check=True)


def query(db: Path, sql: str) -> int:
    """One count from ``db`` (read-only; 0 while the table does not exist yet)."""
    if not db.exists():
        return 0
    try:
        with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True, timeout=30)) as c:
            return int(c.execute(sql).fetchone()[0])
    except sqlite3.OperationalError:
        return 0


def kill_when(old: Path, args: list[str], db: Path, sql: str, low: int, high: int) -> int:
    """Start ``lander ARGS``; SIGKILL its process group once ``low <= sql < high``."""
    print("$", *args, "(killed part-way)", flush=True)
    proc = subprocess.Popen(
        old_lander(old, *args), cwd=old, env=old_env(old), start_new_session=True
    )
    try:
        while True:
            count = query(db, sql)
            if low <= count < high:
                break
            assert proc.poll() is None and count < high, f"missed the window: {count}"
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    wait_reaped(proc.pid)
    return count


def wait_reaped(pid: int) -> None:
    """Wait for the old code's reaper to kill the dead driver's Ray (its own session)."""
    import psutil

    deadline = time.time() + 120
    sessions = [str(p) for p in Path("/tmp/ray").glob(f"session_*_{pid}")]
    while time.time() < deadline:
        alive = []
        for p in psutil.process_iter(["cmdline"]):
            line = " ".join(p.info["cmdline"] or [])
            if f"ray_reaper {pid} " in line or any(s in line for s in sessions):
                alive.append(p)
        if not alive:
            return
        time.sleep(1.0)
    raise SystemExit(f"the Ray of driver {pid} is still running")


def settle(store: Path) -> None:
    """Roll back what a killed writer left half-done, check, and compact each database
    (its contents stay as the old code wrote them; only SQLite's page size changes)."""
    for db in store.glob("*.db"):
        with contextlib.closing(sqlite3.connect(db)) as c:
            assert c.execute("PRAGMA integrity_check").fetchone()[0] == "ok", db
            c.execute("PRAGMA page_size = 512")  # the smallest: most tables hold nothing
            c.execute("VACUUM")
    leftovers = [p.name for p in store.iterdir() if p.name.endswith(("-journal", "-wal", "-shm"))]
    assert not leftovers, leftovers


def fresh(path: Path) -> Path:
    shutil.rmtree(path, ignore_errors=True)
    path.mkdir(parents=True)
    return path


def make_tpe(old: Path) -> None:
    root, spec = PLACE / "tpe", str(HERE / "tpe.toml")
    shutil.rmtree(root, ignore_errors=True)
    run_old(old, "sweep", spec, "--root", str(root), "--n-trials", "1")
    # Killed as soon as trial 1 is RUNNING with its MLflow parent run, while its two Ray
    # tasks (seeds 0-2 and 3-4) train.
    running = (
        "SELECT count(*) FROM trials t JOIN trial_user_attributes a ON a.trial_id = t.trial_id "
        "WHERE t.state = 'RUNNING' AND a.key = 'mlflow_run_id'"
    )
    args = ["sweep", spec, "--root", str(root), "--n-trials", "2"]
    kill_when(old, args, root / "optuna.db", running, 1, 2)
    settle(root)


GRID_CELLS = (
    "SELECT count(*) FROM runs r JOIN tags t ON t.run_uuid = r.run_uuid "
    "WHERE t.key = 'lander.kind' AND t.value = 'cell' AND r.status = 'FINISHED'"
)


def make_grid(old: Path) -> None:
    root, spec = PLACE / "grid", str(HERE / "grid.toml")
    shutil.rmtree(root, ignore_errors=True)
    cells = kill_when(
        old, ["sweep", spec, "--root", str(root)], root / "mlflow.db", GRID_CELLS, 1, 8
    )
    print(f"grid killed with {cells} cells finished", flush=True)
    settle(root)


def finish(old: Path, case: str, where: Path | None) -> dict[str, Any]:
    """Finish a copy of the partial ``case`` store with the old code; its read-back.

    ``where=None``: in the store's own folder (no relocation); else relocated there.
    """
    root = PLACE / case if where is None else where / case
    shutil.rmtree(root, ignore_errors=True)
    shutil.copytree(HERE / case, root)
    if where is not None:
        R.relocate(root, PLACE / case)
    run_old(old, "sweep", str(HERE / f"{case}.toml"), "--root", str(root))
    return read(case, root)


def expected_only(old: Path, rebase: bool = False) -> int:
    """Finish the committed partial stores twice each with the old code and write
    ``expected.json``: the partial stores were written at an AVX-512 Xeon's own kernels,
    and the suite holds today's code to what the old code makes of them at the portable
    level. ``rebase``: OLD is a copy of today's code, at a commit that changed the numbers
    on purpose; the ``final``s become what it makes of the same partial stores."""
    expected: dict[str, Any] = {"made_by": _versions(old, rebase)}
    for case in ("tpe", "grid"):
        shutil.rmtree(PLACE / case, ignore_errors=True)
        shutil.copytree(HERE / case, PLACE / case)
        partial = read(case, PLACE / case)
        first, second = finish(old, case, None), finish(old, case, None)
        assert first == second, f"{case}: two copies finished differently"
        expected[case] = {"name": f"stored-v11-{case}", "partial": partial, "final": first}
    out = HERE / "expected.json"
    out.write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")
    shutil.rmtree(PLACE)
    return 0


def main(argv: list[str]) -> int:
    """``OLD [--finish-only]``: make the partial stores (unless told to reuse those here),
    then finish each three times and write ``expected.json``. ``OLD --expected-only`` and
    ``TODAY --rebase``: see :func:`expected_only`. Either runs at the portable arithmetic level only
    (``lander numerics -- python tests/data/stored_v11/make_fixture.py OLD ...``): the old
    code's commands and their Ray workers inherit its variables."""
    old = Path(argv[0]).resolve()
    check_old_code(old)
    if os.environ.get("NPY_ENABLE_CPU_FEATURES") != "X86_V3":
        raise SystemExit("run at the portable level: lander numerics -- python " + __file__)
    if argv[1:2] in (["--expected-only"], ["--rebase"]):
        return expected_only(old, rebase=argv[1] == "--rebase")
    if "--finish-only" not in argv:
        fresh(PLACE)
        make_tpe(old)
        make_grid(old)
        for case in ("tpe", "grid"):
            shutil.rmtree(HERE / case, ignore_errors=True)
            shutil.copytree(PLACE / case, HERE / case)
    expected: dict[str, Any] = {"made_by": _versions(old)}
    fresh(SCRATCH)
    for case in ("tpe", "grid"):
        shutil.rmtree(PLACE / case, ignore_errors=True)
        shutil.copytree(HERE / case, PLACE / case)
        partial = read(case, PLACE / case)
        runs = {
            "first": finish(old, case, None),
            "second": finish(old, case, None),
            "moved": finish(old, case, fresh(SCRATCH / "moved")),
        }
        for label, got in runs.items():
            (SCRATCH / f"{case}-{label}.json").write_text(json.dumps(got, indent=1, sort_keys=True))
        assert runs["first"] == runs["second"], f"{case}: two copies finished differently"
        assert runs["first"] == runs["moved"], f"{case}: a relocated copy finished differently"
        expected[case] = {"name": f"stored-v11-{case}", "partial": partial, "final": runs["first"]}
    (HERE / "expected.json").write_text(json.dumps(expected, indent=1, sort_keys=True) + "\n")
    shutil.rmtree(PLACE)  # the test must not find the original folder
    shutil.rmtree(SCRATCH)
    return 0


def _versions(old: Path, rebase: bool = False) -> dict[str, str]:
    import mlflow
    import optuna
    import ray
    import torch

    return {
        "code": f"today's code, rebased ({old})" if rebase else f"git archive 866fcf4 ({old})",
        "optuna": optuna.__version__,
        "mlflow": mlflow.__version__,
        "ray": ray.__version__,
        "torch": torch.__version__,
    }


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
