"""The shared options: each defined once (cli/options.py), and never read undefined.

Every ``args.NAME`` a command module reads must be an option or default of each command
that module serves; ``--root``, ``--storage``, ``--tracking-uri``, ``--ray-address``,
``--threads`` and ``--device`` are added only by cli/options.py's parent parsers.
"""

from __future__ import annotations

import argparse
import ast
from collections import defaultdict
from pathlib import Path

import pytest

from cli.main import build_parser

CLI = Path(__file__).resolve().parents[2] / "cli"
SHARED = ("--root", "--storage", "--tracking-uri", "--ray-address", "--threads", "--device")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("the lander parser has no subcommands")


def _defined(parser: argparse.ArgumentParser) -> set[str]:
    return {a.dest for a in parser._actions} | set(parser._defaults) | {"command"}


#: Helpers of cli.options that read a command's args for it, and what they read.
READ_FOR_THE_COMMAND = {"chosen_tracking": {"tracking_uri", "root"}}


def _reads(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    direct = {
        node.attr
        for node in ast.walk(tree)
        if isinstance(node, ast.Attribute)
        and isinstance(node.ctx, ast.Load)
        and isinstance(node.value, ast.Name)
        and node.value.id == "args"
    }
    helped = {
        name
        for node in ast.walk(tree)
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
        for name in READ_FOR_THE_COMMAND.get(node.func.attr, set())
    }
    return direct | helped


def _commands_by_module() -> dict[str, list[tuple[str, argparse.ArgumentParser]]]:
    by_module: dict[str, list[tuple[str, argparse.ArgumentParser]]] = defaultdict(list)
    for name, sub in _subparsers(build_parser()).items():
        by_module[sub.get_default("func").__module__].append((name, sub))
    return dict(by_module)


def undefined_reads() -> list[str]:
    problems = []
    for module, commands in _commands_by_module().items():
        reads = _reads(CLI / f"{module.removeprefix('cli.')}.py")
        for name, sub in commands:
            missing = sorted(reads - _defined(sub))
            if missing:
                problems.append(f"{module} reads {missing}, which `lander {name}` does not define")
    return problems


def test_every_command_has_its_own_module():
    modules = _commands_by_module()
    assert sorted(modules) == [
        "cli.changed_env",
        "cli.dashboard",
        "cli.demos",
        "cli.export",
        "cli.numerics",
        "cli.pareto",
        "cli.report",
        "cli.reproduce",
        "cli.rollout",
        "cli.sweep",
        "cli.train",
        "cli.ui",
        "cli.validate",
    ]
    assert sorted(n for n, _ in modules["cli.sweep"]) == ["quickstart", "sweep"]


def test_no_command_reads_an_option_it_does_not_define():
    assert undefined_reads() == []


def test_a_command_without_its_shared_option_is_caught(monkeypatch):
    from cli import options

    monkeypatch.setattr(options, "root", lambda help=None: argparse.ArgumentParser(add_help=False))
    missing = sorted(undefined_reads())
    assert len(missing) == 9
    for module, command in [
        ("changed_env", "changed-env"),
        ("dashboard", "dashboard"),
        ("export", "export"),
        ("pareto", "pareto"),
        ("report", "report"),
        ("sweep", "quickstart"),
        ("sweep", "sweep"),
        ("ui", "ui"),
        ("validate", "validate"),
    ]:
        assert f"cli.{module} reads ['root'], which `lander {command}` does not define" in missing


def _added_options(path: Path) -> list[str]:
    return [
        node.args[0].value
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.Call)
        and isinstance(node.func, ast.Attribute)
        and node.func.attr == "add_argument"
        and node.args
        and isinstance(node.args[0], ast.Constant)
    ]


def test_shared_options_are_added_only_by_cli_options():
    assert sorted(_added_options(CLI / "options.py")) == sorted(SHARED)
    others = {p.name: _added_options(p) for p in sorted(CLI.glob("*.py")) if p.name != "options.py"}
    from cli.main import COMMANDS

    # Every module that adds options is a command module, and every command module adds some;
    # main.py adds lander's own, --version, and nothing else.
    assert others.pop("main.py") == ["--version"]
    command_files = {m.__name__.rsplit(".", 1)[1] + ".py" for m in COMMANDS}
    assert {n for n, added in others.items() if added} == command_files
    shared = {n: [o for o in added if o in SHARED] for n, added in others.items()}
    assert {n: found for n, found in shared.items() if found} == {}


def test_lander_version_names_the_installed_distribution(capsys) -> None:
    from importlib import metadata

    from cli.main import main

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out.strip() == f"lander {metadata.version('lander-studies')}"


def test_every_command_s_help_says_what_it_does() -> None:
    parser = build_parser()
    for name, command in parser.commands.items():
        text = command.format_help()
        body = text.split("\n\n", 1)[1].strip()
        assert command.description, name
        assert body.startswith(command.description[:30]), (name, body[:80])


def test_a_bundled_spec_is_found_by_its_name(tmp_path, monkeypatch) -> None:
    from studies.spec_files import bundled_spec

    monkeypatch.chdir(tmp_path)
    args = build_parser().parse_command(["sweep", "quickstart.toml"])
    assert args.spec == bundled_spec("quickstart.toml") and args.spec.is_file()
    (tmp_path / "quickstart.toml").write_text("name = 'mine'\n")  # a file here comes first
    assert build_parser().parse_command(["sweep", "quickstart.toml"]).spec == Path(
        "quickstart.toml"
    )


def test_mlflow_tracking_uri_is_the_store_below_what_a_user_typed(monkeypatch, tmp_path) -> None:
    """MLflow's own variable names the tracking store, as for MLflow's tools; a typed
    --tracking-uri and a spec's own tracking_uri come first, the store under --root last."""
    from cli.options import chosen_tracking

    args = argparse.Namespace(tracking_uri=None, root=tmp_path)
    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    assert chosen_tracking(args) == (f"sqlite:///{(tmp_path / 'mlflow.db').resolve()}", "--root")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", "sqlite:////elsewhere/mlflow.db")
    assert chosen_tracking(args) == ("sqlite:////elsewhere/mlflow.db", "MLFLOW_TRACKING_URI")
    assert chosen_tracking(args, "sqlite:////spec.db", "s.toml") == (
        "sqlite:////spec.db",
        "s.toml: tracking_uri",
    )
    typed = argparse.Namespace(tracking_uri="sqlite:////typed.db", root=tmp_path)
    assert chosen_tracking(typed, "sqlite:////spec.db", "s.toml")[1] == "--tracking-uri"


def test_a_bad_mlflow_tracking_uri_is_named_by_the_command(monkeypatch, tmp_path, capsys):
    from tests.cli.helpers import run_main

    spec = Path(__file__).parent / "specs" / "b-tpe-tiny.toml"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"sqlite:///{tmp_path}/no/such/folder/m.db")
    outcome = run_main(["sweep", str(spec), "--root", str(tmp_path / "runs")], capsys)
    assert outcome.code == 2, outcome.err
    assert outcome.error_lines[-1].startswith("lander sweep: error: MLFLOW_TRACKING_URI"), (
        outcome.err
    )
    assert not (tmp_path / "runs").exists()  # refused before anything was written
