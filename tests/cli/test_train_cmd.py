"""``lander train`` as users run it: one writer per folder, damaged checkpoints, --resume."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd

from cli.options import DEVICES, available_devices
from tests.cli.helpers import run_main

ARGS = [
    "--preset",
    "untuned",
    "--seeds",
    "0-1",
    "--test-episodes",
    "0",
    "--agent",
    "batch_size=16",
    "--agent",
    "hidden=[16,16]",
]


def _train(out: Path, episodes: int, *extra: str) -> list[str]:
    return ["train", "--out", str(out), "--episodes", str(episodes), *ARGS, *extra]


def test_a_second_writer_is_refused_while_the_first_runs(tmp_path):
    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    cmd = [sys.executable, "-m", "cli.main"]
    first = subprocess.Popen(
        [*cmd, *_train(out, 200, "--threads", "1")],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while not (out / ".lock").is_file() or not (out / ".lock").read_text():
            assert first.poll() is None and time.monotonic() < deadline, first.stderr
            time.sleep(0.1)
        second = subprocess.run(
            [*cmd, *_train(out, 2)], env=env, capture_output=True, text=True, timeout=120
        )
        assert first.poll() is None  # the first still runs: the refusal was the lock's
    finally:
        first.kill()
        first.wait()
    assert second.returncode == 2
    lines = [ln for ln in second.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, second.stderr
    assert f"{out} is in use by pid {first.pid} (lander train started at " in lines[0]
    assert not (out / "episodes.parquet").exists()
    # Once the first is gone (killed: its lock goes with it), the folder can be written.
    third = subprocess.run([*cmd, *_train(out, 2)], env=env, capture_output=True, text=True)
    assert third.returncode == 0, third.stderr
    assert len(pd.read_parquet(out / "episodes.parquet")) == 4


def test_sigterm_stops_a_run_as_ctrl_c_does_and_says_how_to_resume(tmp_path):
    """A scheduler's stop (SIGTERM) ends `lander train` cleanly: exit 143, a line that
    says --resume continues from the kept checkpoint, the folder's lock released and
    naming no process; the resumed run then finishes."""
    import signal

    out = tmp_path / "run"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parents[2])}
    cmd = [sys.executable, "-m", "cli.main"]
    train = _train(out, 40, "--threads", "1", "--checkpoint-every", "300")
    first = subprocess.Popen(
        [*cmd, *train], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        deadline = time.monotonic() + 120
        while not (out / "checkpoint.pt").is_file():
            assert first.poll() is None and time.monotonic() < deadline, first.stderr
            time.sleep(0.1)
        first.send_signal(signal.SIGTERM)
        _, err = first.communicate(timeout=120)
    finally:
        if first.poll() is None:
            first.kill()
            first.wait()
    assert first.returncode == 143, err[-3000:]
    assert "Traceback" not in err
    assert err.strip().splitlines()[-1] == (
        f"lander train: interrupted; its last checkpoint in {out} is kept: the same command "
        "with --resume continues it"
    )
    assert (out / ".lock").read_text() == ""  # names no process once the run is over
    resumed = subprocess.run([*cmd, *train, "--resume"], env=env, capture_output=True, text=True)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert len(pd.read_parquet(out / "episodes.parquet")) == 80  # 2 seeds x 40 episodes


def test_a_damaged_checkpoint_falls_back_to_the_previous_one(tmp_path, capsys):
    whole = tmp_path / "whole"
    assert run_main(_train(whole, 3), capsys).code == 0
    reference = pd.read_parquet(whole / "episodes.parquet")

    out = tmp_path / "run"
    # Checkpoints every 40 steps: at least two are written, so a previous one exists.
    assert run_main(_train(out, 3, "--checkpoint-every", "40"), capsys).code == 0
    assert (out / "checkpoint.prev.pt").is_file()
    (out / "episodes.parquet").unlink()
    latest = out / "checkpoint.pt"
    latest.write_bytes(latest.read_bytes()[: latest.stat().st_size // 2])  # truncated
    outcome = run_main([*_train(out, 3), "--resume"], capsys)
    assert outcome.code == 0, outcome.err
    assert "checkpoint.pt is damaged" in outcome.err
    assert "resuming from the previous checkpoint" in outcome.err
    pd.testing.assert_frame_equal(reference, pd.read_parquet(out / "episodes.parquet"))

    # Both damaged: one line, exit 2.
    for name in ("checkpoint.pt", "checkpoint.prev.pt"):
        path = out / name
        path.write_bytes(path.read_bytes()[:100])
    outcome = run_main([*_train(out, 3), "--resume"], capsys)
    assert outcome.code == 2 and len(outcome.error_lines) == 1, outcome.err
    assert "no readable checkpoint" in outcome.error_lines[0]
    assert "Traceback" not in outcome.err


def test_checkpoints_are_written_whole_and_keep_the_previous(tmp_path, capsys):
    out = tmp_path / "run"
    assert run_main(_train(out, 2, "--checkpoint-every", "30"), capsys).code == 0
    names = sorted(p.name for p in out.iterdir())
    assert "checkpoint.pt" in names and "checkpoint.prev.pt" in names
    assert not [n for n in names if n.endswith(".tmp")]
    import torch

    latest = torch.load(out / "checkpoint.pt", weights_only=True)
    previous = torch.load(out / "checkpoint.prev.pt", weights_only=True)
    assert previous["global_step"] < latest["global_step"]


def test_a_device_this_machine_lacks_is_one_line_naming_what_it_has(tmp_path, capsys):
    missing = next(d for d in DEVICES if d not in available_devices())
    out = tmp_path / "run"
    outcome = run_main([*_train(out, 1), "--device", missing], capsys)
    assert outcome.code == 2 and len(outcome.error_lines) == 1, outcome.err
    line = outcome.error_lines[0]
    assert "--device" in line and f"{missing} is not available on this machine" in line
    assert "it has: cpu" in line
    assert "Traceback" not in outcome.err and not out.exists()


def test_a_device_that_is_none_is_one_line_naming_the_allowed_ones(tmp_path, capsys):
    out = tmp_path / "run"
    outcome = run_main([*_train(out, 1), "--device", "tpu"], capsys)
    assert outcome.code == 2 and len(outcome.error_lines) == 1, outcome.err
    assert "--device" in outcome.error_lines[0] and "'tpu'" in outcome.error_lines[0]
    assert "allowed: cpu, cuda, mps" in outcome.error_lines[0]
    assert not out.exists()


def test_device_cpu_trains_resumes_and_is_recorded(tmp_path, capsys):
    short = ["--env", "max_steps=120"]
    whole = tmp_path / "whole"
    assert run_main(_train(whole, 2, *short), capsys).code == 0
    out = tmp_path / "run"
    first = run_main(_train(out, 2, *short, "--device", "cpu", "--checkpoint-every", "40"), capsys)
    assert first.code == 0, first.err
    assert json.loads((out / "run.json").read_text())["device"] == "cpu"
    (out / "episodes.parquet").unlink()
    (out / "checkpoint.pt").unlink()  # resume from the one before, 40 steps back
    outcome = run_main([*_train(out, 2, *short), "--device", "cpu", "--resume"], capsys)
    assert outcome.code == 0, outcome.err
    pd.testing.assert_frame_equal(
        pd.read_parquet(whole / "episodes.parquet"), pd.read_parquet(out / "episodes.parquet")
    )


def test_the_commands_load_without_fcntl_as_on_windows():
    # Windows has no fcntl: the lock imports it only where it is taken, so every command,
    # `lander train --help` included, still loads and runs.
    code = (
        "import sys; sys.modules['fcntl'] = None\n"
        "from cli.main import main\n"
        "sys.exit(main(['train', '--help']))\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert "--resume" in done.stdout
