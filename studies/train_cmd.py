"""``lander train``: train K seeds of a named DQN preset, test them, write the outputs.

Outputs in ``--out DIR``: ``episodes.parquet`` (one row per seed and episode),
``checkpoint.pt`` (resumable with ``--resume``), ``test_table.md`` and
``test_episodes.parquet`` (greedy test episodes per seed), ``run.json`` (configuration,
seeds, diverged seeds).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import pandas as pd
import torch
from tqdm import tqdm

from agents.config import PRESET_ENVIRONMENTS
from agents.dqn import CHECKPOINT_NAME, DQNTrainer
from agents.evaluate import evaluate, greedy_policy
from agents.registry import all_presets, check_env_id, kind_of, save_weights
from lander.config import SCENARIOS, EnvConfig, make_config
from lander.demo_file import load_demonstrations
from lander.stats import terminal_table_markdown


def parse_seeds(text: str) -> list[int]:
    """``"0-7"``, ``"1,4,9"``, ``"0-3,10"`` or a count ``"8"`` is not accepted: be explicit."""
    seeds: list[int] = []
    try:
        for part in text.split(","):
            if "-" in part.strip()[1:]:
                lo, hi = part.rsplit("-", 1)
                seeds.extend(range(int(lo), int(hi) + 1))
            else:
                seeds.append(int(part))
    except ValueError:
        raise ValueError(
            f"--seeds {text!r}: expected a range like 0-7 or a list like 1,4,9"
        ) from None
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"--seeds {text!r}: seeds must be distinct and at least one")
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
    p = sub.add_parser("train", help="train seeds of an agent preset (DQN, PPO, SB3 DQN)")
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
        help="environment scenario (default: the preset's)",
    )
    p.add_argument("--episodes", type=int, default=4000, help="training episodes per seed")
    p.add_argument("--seeds", default="0-7", help="e.g. 0-7 or 1,4,9")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--test-episodes", type=int, default=500, help="greedy test episodes per seed")
    p.add_argument("--demos", type=Path, default=None, help="demonstration file (Algorithm 2)")
    p.add_argument("--resume", action="store_true", help="continue the run in --out")
    p.add_argument("--threads", type=int, default=1, help="torch threads")
    p.add_argument(
        "--agent",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a DQN hyperparameter (repeatable)",
    )
    p.add_argument(
        "--env",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override an environment field (repeatable)",
    )
    p.add_argument("--checkpoint-every", type=int, default=50_000, help="steps between checkpoints")
    p.set_defaults(func=run)


def build_configs(args: argparse.Namespace) -> tuple[Any, EnvConfig]:
    kind = kind_of(args.preset)
    check_env_id(args.preset, args.env_id)
    agent = kind.make_config(args.preset, parse_assignments(args.agent, "--agent"))
    scenario, env_overrides = PRESET_ENVIRONMENTS.get(args.preset, ("nominal", {}))
    overrides = dict(env_overrides)
    if args.state is not None:
        overrides["observation"] = args.state
    overrides.update(parse_assignments(args.env, "--env"))
    return agent, make_config(args.scenario or scenario, **overrides)


def run(args: argparse.Namespace) -> int:
    torch.set_num_threads(args.threads)
    agent, env_config = build_configs(args)
    kind = kind_of(args.preset)
    seeds = parse_seeds(args.seeds)
    demos = load_demonstrations(args.demos) if args.demos is not None else None
    out: Path = args.out
    if kind.name == "dqn":
        episodes, policies, diverged = _train_dqn(args, agent, env_config, seeds, demos, out)
    else:
        if args.resume:
            raise ValueError(f"--resume: {kind.name} runs (SB3) cannot be resumed; rerun them")
        if (out / "episodes.parquet").exists():
            raise ValueError(f"{out} already holds a run; pick another --out")
        output = kind.train(agent, env_config, seeds, args.episodes, demos)
        save_weights(output, out)
        episodes, policies, diverged = output.episodes, output.policies, output.diverged
    _write_run_json(args, agent, env_config, seeds, out)
    episodes.to_parquet(out / "episodes.parquet", index=False)
    summary = {"diverged": {str(k): v for k, v in diverged.items()}}
    if diverged:
        print(f"diverged seeds (seed: episode): {diverged}")
    if args.test_episodes > 0:
        _write_test_tables(args, env_config, seeds, policies, diverged, kind.continuous, out)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    print(f"outputs in {out}")
    return 0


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
    }
    (out / "run.json").write_text(json.dumps(data, indent=2))


def _train_dqn(
    args: argparse.Namespace,
    agent: Any,
    env_config: EnvConfig,
    seeds: list[int],
    demos: Any,
    out: Path,
) -> tuple[pd.DataFrame, list[Any], dict[int, int]]:
    has_checkpoint = (out / CHECKPOINT_NAME).is_file()
    if has_checkpoint and not args.resume:
        raise ValueError(
            f"{out} already holds a run; pass --resume to continue it or pick another --out"
        )
    if args.resume and has_checkpoint:
        trainer = DQNTrainer.load_checkpoint(out, demos)
        _check_same_run(trainer, agent, env_config, seeds, args.episodes)
    else:
        trainer = DQNTrainer(agent, env_config, seeds, args.episodes, demos)
    total = args.episodes * len(seeds)
    bar = tqdm(
        total=total, initial=len(trainer.rows), unit="ep", desc="training", dynamic_ncols=True
    )

    def progress(t: DQNTrainer, steps_per_s: float) -> None:
        bar.update(len(t.rows) - bar.n)
        recent = [r["return"] for r in t.rows[-50 * len(seeds) :]]
        mean = sum(recent) / len(recent) if recent else float("nan")
        bar.set_postfix(mean_return=f"{mean:.1f}", steps_per_s=f"{steps_per_s * len(seeds):.0f}")

    trainer.run(checkpoint_dir=out, checkpoint_every_steps=args.checkpoint_every, progress=progress)
    bar.update(len(trainer.rows) - bar.n)
    bar.close()
    result = trainer.result()
    policies = [greedy_policy(result.params, i) for i in range(len(seeds))]
    return result.episodes, policies, result.diverged


def _write_test_tables(
    args: argparse.Namespace,
    env_config: EnvConfig,
    seeds: list[int],
    policies: list[Any],
    diverged: dict[int, int],
    continuous: bool,
    out: Path,
) -> None:
    sections, frames = [], []
    for seed, policy in zip(seeds, policies, strict=True):
        if seed in diverged:
            sections.append(f"## seed {seed}\n\ndiverged during episode {diverged[seed]}\n")
            continue
        _, frame = evaluate(
            policy, args.test_episodes, config=env_config, seed=seed, continuous=continuous
        )
        frame.insert(0, "seed", seed)
        frames.append(frame)
        table = terminal_table_markdown(frame, v_lim_mps=env_config.v_lim_mps)
        sections.append(f"## seed {seed}\n\n{table}\n")
    if frames:
        pooled = pd.concat(frames, ignore_index=True)
        pooled.to_parquet(out / "test_episodes.parquet", index=False)
        table = terminal_table_markdown(pooled, v_lim_mps=env_config.v_lim_mps)
        sections.insert(0, f"## all seeds\n\n{table}\n")
    text = f"# Test episodes: {args.preset}, {args.test_episodes} per seed\n\n" + "\n".join(
        sections
    )
    (out / "test_table.md").write_text(text)
    print(text.split("## seed")[0])


def _check_same_run(
    trainer: DQNTrainer, agent: Any, env: EnvConfig, seeds: list[int], episodes: int
) -> None:
    problems = []
    if trainer.config != agent:
        diff = [k for k, v in agent.to_dict().items() if trainer.config.to_dict()[k] != v]
        problems.append(f"hyperparameters differ ({diff})")
    if trainer.env_config != env:
        diff = [k for k, v in env.to_dict().items() if trainer.env_config.to_dict()[k] != v]
        problems.append(f"environment differs ({diff})")
    if trainer.seeds != seeds:
        problems.append(f"seeds differ (stored {trainer.seeds})")
    if trainer.n_episodes != episodes:
        problems.append(f"episodes differ (stored {trainer.n_episodes})")
    if problems:
        raise ValueError(
            "--resume: the stored run does not match these options: " + "; ".join(problems)
        )
