"""Bad input for ``lander train`` and ``lander demos``: exit 2, one line, nothing written."""

from __future__ import annotations

import pytest

from tests.cli.helpers import run_main, tree_state, write_altered_demos, write_pickled_demos

TINY = ["--episodes", "1", "--seeds", "0", "--test-episodes", "0"]
TRAIN = ["train", "--out", "run", *TINY]
DEMO_AGENT = ["--agent", "k_demo=26", "--agent", "batch_size=78"]

CASES = [
    (["train", "--out", "run", "--checkpoint-every", "0", *TINY], "--checkpoint-every"),
    (["train", "--out", "afile", *TINY], "afile exists and is not a folder"),
    (["train", "--out", "run", "--episodes", "0"], "--episodes"),
    (["train", "--out", "run", "--episodes", "-1"], "--episodes"),
    (["train", "--out", "run", "--test-episodes", "-1"], "--test-episodes"),
    (["train", "--out", "run", "--threads", "0"], "--threads"),
    ([*TRAIN, "--seeds", "0-x"], "--seeds"),
    ([*TRAIN, "--seeds", "7-0"], "--seeds '7-0': the range 7-0 ends below its start; allowed"),
    ([*TRAIN, "--seeds", "0-1000000000"], "1000000001 seeds; allowed: at most 10000"),
    ([*TRAIN, "--seeds", ""], "--seeds"),
    ([*TRAIN, "--seeds", "1,1"], "--seeds"),
    ([*TRAIN, "--seeds", "-3"], "--seeds"),
    ([*TRAIN, "--agent", "foo=1"], "unknown DQN field(s) ['foo']; allowed: ['batch_size'"),
    ([*TRAIN, "--agent", "lr=abc"], "lr = 'abc'"),
    ([*TRAIN, "--agent", "gamma=abc"], "gamma = 'abc' has the wrong type"),
    ([*TRAIN, "--agent", "nokey"], "--agent 'nokey': expected KEY=VALUE"),
    ([*TRAIN, "--env", "foo=1"], "unknown environment field(s) ['foo']"),
    ([*TRAIN, "--demos", "missing.npz"], "missing.npz: no such file"),
    ([*TRAIN, *DEMO_AGENT, "--demos", "empty.npz"], "empty.npz: not a demonstration file (empty"),
    ([*TRAIN, *DEMO_AGENT, "--demos", "afolder"], "--demos: afolder is a folder; allowed: a file"),
    ([*TRAIN, *DEMO_AGENT, "--demos", "pickled.npz"], "(it holds pickled objects"),
    ([*TRAIN, *DEMO_AGENT, "--demos", "demos.npz"], "--demos: demos.npz: not a demonstration "),
    ([*TRAIN, *DEMO_AGENT, "--demos", "nan.npz"], "nan.npz: its obs array holds NaN or infinite"),
    (
        [*TRAIN, *DEMO_AGENT, "--demos", "far.npz"],
        "its actions run from 100 to 126; allowed: 0 to 26, the environment's 27 actions",
    ),
    ([*TRAIN, "--demos", "demos.npz"], "k_demo = 0, so no demonstration would be drawn"),
    (
        [*TRAIN, *DEMO_AGENT],
        "--demos: k_demo = 26 (preset 'reward-optimised') draws from a demonstration",
    ),
    ([*TRAIN, "--preset", "pretraining"], "k_demo = 26 (preset 'pretraining') draws from a"),
    ([*TRAIN, "--env", 'scenario="moon"'], "--env scenario=...: set it with --scenario"),
    ([*TRAIN, "--env", 'observation="raw"'], "--env observation=...: set it with --state"),
    ([*TRAIN, "--state", "bad"], "--state"),
    ([*TRAIN, "--device", "tpu"], "'tpu' is not a device; allowed: cpu, cuda, mps"),
    ([*TRAIN, "--env-id", "lander/PoweredDescentContinuous-v0"], "needs lander/PoweredDescent-v0"),
    ([*TRAIN, "--resume"], "--resume: run holds no checkpoint"),
    ([*TRAIN, "--preset", "nope"], "--preset"),
    ([*TRAIN, "--preset", "sb3-dqn", "--agent", "foo=1"], "unknown SB3 DQN field(s) ['foo']"),
    ([*TRAIN, "--preset", "sb3-dqn", "--agent", "eps_start=7"], "eps_start = 7"),
    ([*TRAIN, "--preset", "sb3-dqn", "--agent", "target_sync_steps=0"], "target_sync_steps = 0"),
    ([*TRAIN, "--preset", "sb3-dqn", "--agent", "replay_capacity=-5"], "replay_capacity = -5"),
    ([*TRAIN, "--preset", "ppo-default", "--agent", "foo=1"], "unknown PPO field(s) ['foo']"),
    ([*TRAIN, "--preset", "ppo-default", "--agent", "n_envs=0"], "n_envs"),
    ([*TRAIN, "--preset", "ppo-default", "--resume"], "cannot be resumed"),
    ([*TRAIN, "--preset", "ppo-default", "--demos", "demos.npz"], "--demos"),
    (
        [*TRAIN, "--preset", "ppo-default", "--checkpoint-every", "100"],
        "--checkpoint-every: the ppo agent of preset 'ppo-default' writes no checkpoints",
    ),
    (["demos", "--degrees", "2,2,2"], "--degrees 2,2,2: it sets the fit of --fit-target-velocity"),
    (["demos", "--fit-target-velocity", "--degrees", "a,b"], "--degrees 'a,b'"),
    (["demos", "--fit-target-velocity", "--degrees", "2,3"], "--degrees '2,3'"),
    (["demos", "--nodes", "0"], "--nodes"),
    (["demos", "--out", "afolder"], "afolder is a folder"),
    (["demos", "--state", "bad"], "--state"),
]


@pytest.mark.parametrize(("argv", "fragment"), CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_line_and_changes_nothing(argv, fragment, tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "afile").write_text("x")
    (tmp_path / "afolder").mkdir()
    (tmp_path / "demos.npz").write_bytes(b"not checked before the agent")
    (tmp_path / "empty.npz").write_bytes(b"")
    write_pickled_demos(tmp_path / "pickled.npz")
    write_altered_demos(tmp_path / "nan.npz", obs=float("nan"))  # shaped, 27 actions
    write_altered_demos(tmp_path / "far.npz", action=100)
    before = tree_state(tmp_path)
    outcome = run_main(argv, capsys)
    assert outcome.code == 2, outcome.err
    assert len(outcome.error_lines) == 1, outcome.err
    assert fragment in outcome.error_lines[0]
    assert "Traceback" not in outcome.err
    assert tree_state(tmp_path) == before
