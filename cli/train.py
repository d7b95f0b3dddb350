"""``lander train``: train K seeds of a named agent preset, test them, write the outputs.

Outputs in ``--out DIR``: ``episodes.parquet`` (one row per seed and episode),
``checkpoint.pt`` and the one before it, ``checkpoint.prev.pt`` (DQN; resumable with
``--resume``), ``test_table.md`` and ``test_episodes.parquet`` (greedy test episodes per
seed), ``run.json`` (configuration, seeds, device), ``summary.json`` (diverged seeds).

``--device cuda`` (or ``mps``) trains the DQN networks there; the environments stay on the
CPU. Only ``cpu`` promises numbers bit for bit the same as other CPU runs; a checkpoint
written on one device resumes on any other.

Every option is checked before any work starts or anything is written. While a run
writes into ``DIR`` it holds an exclusive lock on ``DIR/.lock``: a second ``lander train``
into the same folder is refused.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pandas as pd

from agents.config import PRESET_ENVIRONMENTS, AgentConfigError
from agents.registry import (
    AgentKind,
    Checkpoints,
    ResumableTrainer,
    TrainOutput,
    all_presets,
    check_env_id,
    kind_of,
)
from cli import options
from cli.args import (
    check_seed_ranges,
    existing_file,
    nonnegative_int,
    output_dir,
    positive_int,
)
from cli.progress import progress_bar
from lander import numerics
from lander.config import SCENARIOS, EnvConfig, make_config
from lander.demo_file import DemoFileError, load_for
from lander.stats import terminal_table_markdown
from lander.vocabulary import CHECKPOINT_FILE, CURVE_FILE, PREVIOUS_CHECKPOINT_FILE, TEST_FILE
from studies.engine.signals import raise_if_stopped, stop_signals_raise, stop_status

LOCK_NAME = ".lock"
DEFAULT_CHECKPOINT_EVERY = 50_000
"""Environment steps between a DQN run's checkpoints unless --checkpoint-every says."""


def _try_lock(fd: int) -> None:
    """An exclusive lock on ``fd`` without waiting (BlockingIOError when it is held):
    ``flock`` on POSIX, ``msvcrt.locking`` on its first byte on Windows (which has no
    fcntl: imported here, so that every other command runs there too)."""
    if sys.platform == "win32":
        import msvcrt

        try:
            os.lseek(fd, 0, os.SEEK_SET)
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)  # type: ignore[attr-defined]
        except OSError as exc:
            raise BlockingIOError(str(exc)) from None
        return
    import fcntl

    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)


def _read_from_start(fd: int) -> bytes:
    os.lseek(fd, 0, os.SEEK_SET)
    return os.read(fd, 4096)


def _rewrite(fd: int, text: str) -> None:
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, text.encode())


def parse_seeds(text: str) -> list[int]:
    """Seeds from ``"0-7"``, ``"1,4,9"`` or ``"0-3,10"`` (``"8"`` is seed 8, not a count)."""
    ranges: list[tuple[int, int]] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                start, end = part.rsplit("-", 1)
                ranges.append((int(start), int(end)))
            else:
                ranges.append((int(part), int(part)))
    except ValueError:
        raise ValueError(
            f"--seeds {text!r}: expected a range like 0-7 or a list like 1,4,9"
        ) from None
    try:
        check_seed_ranges(text, ranges)
    except ValueError as exc:
        raise ValueError(f"--seeds {exc}") from None
    seeds = [seed for lo, hi in ranges for seed in range(lo, hi + 1)]
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"--seeds {text!r}: seeds must be distinct integers >= 0, at least one")
    return seeds


def parse_assignments(items: list[str], option: str) -> dict[str, Any]:
    """``KEY=VALUE`` pairs; VALUE is read as JSON when it parses, else as a string."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"{option} {item!r}: expected KEY=VALUE")
        key, value = item.split("=", 1)
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def add_parser(sub: Any) -> None:
    p = sub.add_parser(
        "train",
        parents=[options.threads(), options.device()],
        help="train seeds of an agent preset (DQN, PPO, SB3 DQN)",
    )
    p.add_argument("--preset", choices=all_presets(), default="reward-optimised")
    p.add_argument(
        "--env-id",
        default=None,
        help="env id to check against the preset (default: the preset's own)",
    )
    p.add_argument(
        "--state",
        choices=["shaped", "raw"],
        default=None,
        help="observation type (default: the preset's)",
    )
    p.add_argument(
        "--scenario",
        choices=sorted(SCENARIOS),
        default=None,
        help="environment scenario (default: the preset's); another scenario brings its "
        "own environment, and the preset keeps only its observation type",
    )
    p.add_argument(
        "--episodes", type=positive_int, default=4000, help="training episodes per seed (>= 1)"
    )
    p.add_argument(
        "--seeds", default="0-7", help="distinct seeds >= 0, e.g. 0-7 or 1,4,9 or 0-3,10"
    )
    p.add_argument(
        "--out",
        type=output_dir,
        required=True,
        help="output folder; one run per folder, locked while a run writes into it",
    )
    p.add_argument(
        "--test-episodes",
        type=nonnegative_int,
        default=500,
        help="greedy test episodes per seed (0: no test)",
    )
    p.add_argument(
        "--demos", type=existing_file, default=None, help="demonstration file (Algorithm 2)"
    )
    p.add_argument(
        "--resume",
        action="store_true",
        help="continue the DQN run stored in --out (from checkpoint.pt, or checkpoint.prev.pt "
        "if that is damaged); refused when --out holds no checkpoint",
    )
    p.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a hyperparameter of the preset (repeatable; VALUE read as JSON)",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help=(
            "override an environment field (repeatable; VALUE read as JSON; "
            "scenario and observation are set with --scenario and --state)"
        ),
    )
    p.add_argument(
        "--checkpoint-every",
        type=positive_int,
        default=None,
        help="environment steps between DQN checkpoints (>= 1; default 50000; DQN only)",
    )
    p.set_defaults(func=run)


def build_configs(args: argparse.Namespace) -> tuple[Any, EnvConfig]:
    kind = kind_of(args.preset)
    check_env_id(args.preset, args.env_id)
    try:
        agent = kind.make_config(args.preset, parse_assignments(args.agent, "--agent"))
    except AgentConfigError as exc:
        raise AgentConfigError(f"--agent: {exc}") from None
    scenario, env_overrides = PRESET_ENVIRONMENTS.get(args.preset, ("nominal", {}))
    overrides = dict(env_overrides)
    if args.scenario is not None and args.scenario != scenario:
        # Another scenario brings its own environment (e.g. the 10.6 kN lateral thrust of
        # the demonstrations); the preset keeps only its observation type.
        overrides = {k: v for k, v in overrides.items() if k == "observation"}
    if args.state is not None:
        overrides["observation"] = args.state
    env_assignments = parse_assignments(args.env, "--env")
    # Fields that have their own option are set there, so that two options never disagree.
    for name, option in (("scenario", "--scenario"), ("observation", "--state")):
        if name in env_assignments:
            raise ValueError(f"--env {name}=...: set it with {option} instead")
    overrides.update(env_assignments)
    try:
        return agent, make_config(args.scenario or scenario, **overrides)
    except (ValueError, TypeError) as exc:
        raise ValueError(f"--env: {exc}") from None


def run(args: argparse.Namespace) -> int:
    agent, env_config = build_configs(args)
    kind = kind_of(args.preset)
    seeds = parse_seeds(args.seeds)
    if args.demos is not None and not kind.accepts_demos:
        raise ValueError(f"--demos: the {kind.name} agent does not use demonstrations")
    if args.demos is not None and getattr(agent, "k_demo", 0) == 0:
        raise ValueError(
            f"--demos: preset {args.preset!r} has k_demo = 0, so no demonstration would be "
            "drawn; allowed: --agent k_demo=N with N > 0 (the thesis: k_demo=26 batch_size=78), "
            "or no --demos"
        )
    if args.demos is None and getattr(agent, "k_demo", 0) > 0:
        raise ValueError(
            f"--demos: k_demo = {agent.k_demo} (preset {args.preset!r}) draws from a "
            "demonstration file; allowed: --demos FILE (made by lander demos), or --agent k_demo=0"
        )
    if args.device != "cpu" and kind.checkpoints is None:
        raise ValueError(f"--device {args.device}: the {kind.name} agent trains on cpu only")
    if args.checkpoint_every is not None and kind.checkpoints is None:
        raise ValueError(
            f"--checkpoint-every: the {kind.name} agent of preset {args.preset!r} writes no "
            "checkpoints; allowed: a DQN preset, or no --checkpoint-every"
        )
    try:
        demos = load_for(args.demos, env_config) if args.demos is not None else None
    except DemoFileError as exc:
        raise ValueError(f"--demos: {exc}") from None
    out: Path = args.out
    _check_out(args, kind, out)  # before anything is created
    out.mkdir(parents=True, exist_ok=True)
    try:  # SIGTERM and SIGHUP (a scheduler's stop) end the run as Ctrl-C does
        with stop_signals_raise(), lock_folder(out):
            _train_in(args, kind, agent, env_config, seeds, demos, out)
    except KeyboardInterrupt:
        files = kind.checkpoints.files if kind.checkpoints is not None else ()
        kept = (
            f"its last checkpoint in {out} is kept: the same command with --resume continues it"
            if any((out / n).is_file() for n in files)
            else "nothing to resume (no checkpoint was written yet)"
        )
        print(f"lander train: interrupted; {kept}", file=sys.stderr)
        return stop_status()
    print(f"outputs in {out}")
    return 0


def _train_in(
    args: argparse.Namespace,
    kind: AgentKind,
    agent: Any,
    env_config: EnvConfig,
    seeds: list[int],
    demos: Any,
    out: Path,
) -> None:
    """The run itself, in its locked ``--out``."""
    _check_out(args, kind, out)  # again, now that no other run can write here
    import torch

    torch.set_num_threads(args.threads)
    if kind.checkpoints is not None:
        output = _train_resumable(args, kind.checkpoints, agent, env_config, seeds, demos)
    else:
        output = kind.train(agent, env_config, seeds, args.episodes, demos)
        kind.save_weights(output, out)
    diverged = output.diverged
    _write_run_json(args, agent, env_config, seeds, out)
    output.episodes.to_parquet(out / CURVE_FILE, index=False)
    summary = {"diverged": {str(k): v for k, v in diverged.items()}}
    if diverged:
        print(f"diverged seeds (seed: episode): {diverged}")
    if args.test_episodes > 0:
        _write_test_tables(args, kind, env_config, seeds, output.policies, diverged, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))


def _check_out(args: argparse.Namespace, kind: AgentKind, out: Path) -> None:
    """Refuse an --out that holds another run, or a --resume with nothing to resume."""
    files = (
        kind.checkpoints.files
        if kind.checkpoints is not None
        else (CHECKPOINT_FILE, PREVIOUS_CHECKPOINT_FILE)
    )
    has_checkpoint = any((out / n).is_file() for n in files)
    has_run = has_checkpoint or (out / CURVE_FILE).exists()
    if kind.checkpoints is None:
        if args.resume:
            raise ValueError(f"--resume: {kind.name} runs cannot be resumed; rerun them")
        if has_run:
            raise ValueError(f"--out {out} already holds a run; pick another --out")
        return
    if args.resume and not has_checkpoint:
        raise ValueError(f"--resume: {out} holds no checkpoint ({files[0]}) to resume")
    if not args.resume and has_run:
        raise ValueError(
            f"--out {out} already holds a run; pass --resume to continue it or pick another --out"
        )


@contextmanager
def lock_folder(out: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``out/.lock`` for the whole run (released on exit).

    A folder already locked by another process is a ValueError naming that process.
    """
    fd = os.open(out / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o644)
    held = False
    try:
        try:
            _try_lock(fd)
        except BlockingIOError:
            holder = _read_from_start(fd).decode(errors="replace").strip() or "another process"
            raise ValueError(f"{out} is in use by {holder}") from None
        held = True
        started = time.strftime("%Y-%m-%d %H:%M:%S %z")
        _rewrite(fd, f"pid {os.getpid()} (lander train started at {started})\n")
        yield
    finally:
        if held:  # the run is over: the file names no process any more
            os.ftruncate(fd, 0)
        os.close(fd)  # releases the lock


def _write_run_json(
    args: argparse.Namespace, agent: Any, env: EnvConfig, seeds: list[int], out: Path
) -> None:
    out.mkdir(parents=True, exist_ok=True)
    data = {
        "preset": args.preset,
        "agent_kind": kind_of(args.preset).name,
        "agent": agent.to_dict(),
        "env": env.to_dict(),
        "seeds": seeds,
        "episodes": args.episodes,
        "demos": None if args.demos is None else str(args.demos),
        "device": args.device,
        "threads": args.threads,
        # The arithmetic that made the numbers (level, CPU, kernels, library versions):
        # on the CPU, the same config and seeds give the same numbers at the same level.
        "numerics": numerics.in_force(load_torch=True).to_dict(),
    }
    (out / "run.json").write_text(json.dumps(data, indent=2))


def _train_resumable(
    args: argparse.Namespace,
    checkpoints: Checkpoints,
    agent: Any,
    env_config: EnvConfig,
    seeds: list[int],
    demos: Any,
) -> TrainOutput:
    """Train with checkpoints in --out (resuming the one there with --resume)."""
    out: Path = args.out
    if args.resume:
        trainer = checkpoints.resume(out, demos, _say, device=args.device)
        _check_same_run(trainer, agent, env_config, seeds, args.episodes)
    else:
        trainer = checkpoints.start(
            agent, env_config, seeds, args.episodes, demos, device=args.device
        )
    total = args.episodes * len(seeds)
    bar = progress_bar(total=total, initial=len(trainer.rows), unit="ep", desc="training")

    def progress(t: ResumableTrainer, steps_per_s: float) -> None:
        recent = [r["return"] for r in t.rows[-50 * len(seeds) :]]
        mean = sum(recent) / len(recent) if recent else float("nan")
        rate = f"{steps_per_s * len(seeds):.0f}"
        bar.set_postfix(mean_return=f"{mean:.1f}", steps_per_s=rate, refresh=False)
        bar.update(len(t.rows) - bar.n)  # draws the postfix too (off a terminal, now and then)
        raise_if_stopped()  # a stop whose KeyboardInterrupt a finaliser swallowed

    try:
        every = args.checkpoint_every or DEFAULT_CHECKPOINT_EVERY
        trainer.run(checkpoint_dir=out, checkpoint_every_steps=every, progress=progress)
        bar.update(len(trainer.rows) - bar.n)
    finally:  # also when stopped: the bar's last line comes before what the command says
        bar.close()
    return checkpoints.output(trainer)


def _say(text: str) -> None:
    print(f"lander train: {text}", file=sys.stderr)


def _write_test_tables(
    args: argparse.Namespace,
    kind: AgentKind,
    env_config: EnvConfig,
    seeds: list[int],
    policies: list[Any],
    diverged: dict[int, int],
    out: Path,
) -> None:
    sections, frames = [], []
    for seed, policy in zip(seeds, policies, strict=True):
        if seed in diverged:
            sections.append(f"## seed {seed}\n\ndiverged during episode {diverged[seed]}\n")
            continue
        _, frame = kind.evaluate(policy, args.test_episodes, env_config, seed)
        frame.insert(0, "seed", seed)
        frames.append(frame)
        table = terminal_table_markdown(frame, v_lim_mps=env_config.v_lim_mps)
        sections.append(f"## seed {seed}\n\n{table}\n")
    if frames:
        pooled = pd.concat(frames, ignore_index=True)
        pooled.to_parquet(out / TEST_FILE, index=False)
        table = terminal_table_markdown(pooled, v_lim_mps=env_config.v_lim_mps)
        sections.insert(0, f"## all seeds\n\n{table}\n")
    text = f"# Test episodes: {args.preset}, {args.test_episodes} per seed\n\n" + "\n".join(
        sections
    )
    (out / "test_table.md").write_text(text)
    print(text.split("## seed")[0])


def _check_same_run(
    trainer: ResumableTrainer, agent: Any, env: EnvConfig, seeds: list[int], episodes: int
) -> None:
    problems = Checkpoints.differences(trainer, agent, env, seeds, episodes)
    if problems:
        raise ValueError(
            "--resume: the stored run does not match these options: " + "; ".join(problems)
        )
