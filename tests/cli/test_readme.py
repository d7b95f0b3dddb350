"""README.md is the contract: every command of its shell blocks works as a user types it.

Each command line of a fenced ``bash`` block (backslash continuations joined, ``#``
comments dropped) is one test, run in README order in one temporary workspace, because
later commands read what earlier ones wrote. A ``lander`` line runs as typed through the
installed ``lander`` script (cwd = the workspace, ``--root <workspace>/runs`` added where
the subcommand has ``--root``). Any line may be listed in ``readme_commands.toml``, which
says what runs instead (a tiny stand-in spec under ``specs/readme/`` with the same study
name, a smaller budget, a free port), starts it as a server (HTTP 200, then SIGTERM must
stop it and close its port), or checks it without running it (parse-only, with a reason).
A line that is neither a ``lander`` command nor listed fails the suite, so a new README
command needs a map entry. A command that runs must print none of the libraries' INFO
lines (``LIBRARY_INFO``): its output is its own lines and progress bars. The ``python``
blocks run too; a bare expression followed by a comment must have the value the comment
states (``x  # 'optimal', 41.7 s``).
"""

from __future__ import annotations

import argparse
import ast
import contextlib
import functools
import glob
import io
import json
import os
import re
import shlex
import shutil
import signal
import socket
import subprocess
import sys
import time
import tokenize
import tomllib
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NoReturn

import pytest

REPO = Path(__file__).resolve().parents[2]
README = REPO / "README.md"
MAP_FILE = Path(__file__).with_name("readme_commands.toml")
STAND_INS = Path(__file__).resolve().parent / "specs" / "readme"

SHELL_LANGS = frozenset({"bash", "sh", "shell", "console"})
MODES = frozenset({"run", "server", "parse-only"})
CHECKS = frozenset(
    {
        "make-target",
        "help-options",
        "lander-parser",
        "cp",
        "compose",
        "bash-script",
        "pytest-marker",
    }
)
ENTRY_KEYS = frozenset(
    {
        "readme",
        "mode",
        "run",
        "why",
        "check",
        "url",
        "expect_files",
        "expect_stdout",
        "expect_stderr",
        "timeout_s",
    }
)
DEFAULT_TIMEOUT_S = 300.0
SERVER_START_S = 150.0
"""How long a server may take to answer its first HTTP 200."""
SERVER_STOP_S = 20.0
"""How long a server may take to exit and close its port after SIGTERM."""
TAIL_CHARS = 4000
ASSIGNMENT = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*=")
LIBRARY_INFO = re.compile(
    r"INFO mlflow|INFO alembic|\[I \d{4}-\d\d-\d\d [\d:,.]+\]|INFO worker\.py|"
    r"Started a local Ray instance|Creating initial MLflow database tables|Downloading artifacts"
)
"""Libraries' INFO lines (MLflow creating its tables, Optuna creating a study, Ray
starting, MLflow's download bar): a command's output is its own lines and bars only."""


# --------------------------------------------------------------------- reading README


@dataclass(frozen=True)
class Step:
    """One command line of a ``bash`` block, or one ``python`` block, of the README."""

    kind: str
    """``"bash"`` or ``"python"``."""
    text: str
    """The normalised command line, or the block's source."""
    line: int
    """The README line it starts on."""


def strip_comment(line: str) -> str:
    """``line`` without its shell comment: a ``#`` that starts a word, outside quotes."""
    quote = ""
    escaped = False
    for i, ch in enumerate(line):
        if escaped:
            escaped = False
        elif ch == "\\" and quote != "'":
            escaped = True
        elif quote:
            if ch == quote:
                quote = ""
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i]
    return line


def normalise(command: str) -> str:
    """One spelling per command: words split as the shell does, joined by single spaces."""
    return shlex.join(shlex.split(command))


def extract_steps(text: str, source: str = "README.md") -> list[Step]:
    """The command lines of ``text``'s shell blocks and its python blocks, in order."""
    steps: list[Step] = []
    lang: str | None = None
    pending = ""
    start = 0
    block: list[str] = []
    block_start = 0
    for n, raw in enumerate(text.splitlines(), 1):
        fence = raw.strip()
        if fence.startswith("```"):
            if lang is None:
                lang = fence[3:].strip().lower() or "text"
                block, block_start = [], n + 1
                continue
            if pending:
                raise ValueError(f"{source}:{start}: the block ends inside a continued line")
            if lang == "python":
                steps.append(Step("python", "\n".join(block) + "\n", block_start))
            lang = None
            continue
        if lang == "python":
            block.append(raw)
        elif lang in SHELL_LANGS:
            piece = strip_comment(raw).rstrip()
            if not pending:
                start = n
            if piece.endswith("\\"):
                pending += piece[:-1] + " "
                continue
            command = (pending + piece).strip()
            pending = ""
            if command:
                steps.append(Step("bash", normalise(command), start))
    if lang is not None:
        raise ValueError(f"{source}: a ``` block is never closed")
    return steps


# --------------------------------------------------------------------- the map file


@dataclass(frozen=True)
class Entry:
    """What the harness does with one README command line (see readme_commands.toml)."""

    readme: str
    mode: str
    run: str | None = None
    why: str = ""
    check: str | None = None
    url: str | None = None
    expect_files: tuple[str, ...] = ()
    expect_stdout: tuple[str, ...] = ()
    expect_stderr: tuple[str, ...] = ()
    timeout_s: float = DEFAULT_TIMEOUT_S


def load_map(text: str, source: str = MAP_FILE.name) -> dict[str, Entry]:
    """The map's entries by normalised README line; a malformed entry is a ValueError."""
    entries: dict[str, Entry] = {}
    for i, raw in enumerate(tomllib.loads(text).get("command", []), 1):
        where = f"{source}: command {i} ({raw.get('readme', '?')!r})"
        unknown = set(raw) - ENTRY_KEYS
        if unknown:
            raise ValueError(f"{where}: unknown keys {sorted(unknown)}")
        mode = raw.get("mode")
        if mode not in MODES:
            raise ValueError(f"{where}: mode must be one of {sorted(MODES)}")
        if (mode == "parse-only" or "run" in raw) and not raw.get("why"):
            raise ValueError(f"{where}: say `why` it is changed or not run")
        if mode == "parse-only" and raw.get("check") not in CHECKS:
            raise ValueError(f"{where}: check must be one of {sorted(CHECKS)}")
        if mode == "server" and not (raw.get("run") and raw.get("url")):
            raise ValueError(f"{where}: a server needs `run` (with {{port}}) and `url`")
        entry = Entry(
            readme=normalise(raw["readme"]),
            mode=mode,
            run=raw.get("run"),
            why=raw.get("why", ""),
            check=raw.get("check"),
            url=raw.get("url"),
            expect_files=tuple(raw.get("expect_files", ())),
            expect_stdout=tuple(raw.get("expect_stdout", ())),
            expect_stderr=tuple(raw.get("expect_stderr", ())),
            timeout_s=float(raw.get("timeout_s", DEFAULT_TIMEOUT_S)),
        )
        if entry.readme in entries:
            raise ValueError(f"{where}: listed twice")
        entries[entry.readme] = entry
    return entries


@dataclass(frozen=True)
class Planned:
    """A README step with what the harness will do with it."""

    index: int
    step: Step
    entry: Entry | None
    """None for a python block."""
    problem: str | None = None
    """Set when the step can be neither run nor checked."""
    same_as: int | None = None
    """A server or parse-only line that an earlier step already ran or checked."""

    @property
    def label(self) -> str:
        what = "python block" if self.step.kind == "python" else self.step.text
        what = what if len(what) <= 90 else what[:87] + "..."
        if self.same_as is not None:
            what += f" (as step {self.same_as})"
        return f"{self.index:02d} L{self.step.line} {what}"


def _words(command: str) -> tuple[dict[str, str], list[str]]:
    """``VAR=value`` prefixes and the words of the command after them."""
    tokens = shlex.split(command)
    env: dict[str, str] = {}
    while tokens and ASSIGNMENT.match(tokens[0]):
        name, value = tokens.pop(0).split("=", 1)
        env[name] = value
    return env, tokens


def plan(steps: list[Step], mapping: dict[str, Entry]) -> list[Planned]:
    """Every step with its map entry; a ``lander`` line without one runs as typed; any
    other line without one is a problem."""
    planned: list[Planned] = []
    first: dict[str, int] = {}
    for index, step in enumerate(steps, 1):
        if step.kind == "python":
            planned.append(Planned(index, step, None))
            continue
        entry = mapping.get(step.text)
        if entry is None and _words(step.text)[1][:1] == ["lander"]:
            entry = Entry(readme=step.text, mode="run")
        same_as = None
        if entry is not None and entry.mode in ("server", "parse-only"):
            same_as = first.get(step.text)  # stateless: running it again shows nothing new
            first.setdefault(step.text, index)
        problem = None
        if entry is None:
            problem = (
                f"README.md:{step.line}: `{step.text}` is neither a `lander` command (run as "
                f"typed) nor listed in tests/cli/{MAP_FILE.name}; add a [[command]] entry "
                "that runs it, maps it to a stand-in, or marks it parse-only with a reason"
            )
        planned.append(Planned(index, step, entry, problem, same_as))
    return planned


def stale_entries(steps: list[Step], mapping: dict[str, Entry]) -> list[str]:
    """Map entries for lines the README no longer has."""
    lines = {s.text for s in steps if s.kind == "bash"}
    return [readme for readme in mapping if readme not in lines]


# --------------------------------------------------------------------- python blocks


_NUMBER = re.compile(r"([-+]?\d+(?:\.(\d+))?)(?:\s+\S.*)?")


def _split_items(text: str) -> list[str]:
    items, depth, quote, current = [], 0, "", ""
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch in "([{":
            depth += 1
        elif ch in ")]}":
            depth -= 1
        elif ch == "," and depth == 0:
            items.append(current.strip())
            current = ""
            continue
        current += ch
    items.append(current.strip())
    return items


def check_claim(value: Any, comment: str) -> None:
    """``value`` is what ``comment`` states: comma-separated literals or numbers with an
    optional unit, a number matching to the precision it is written with."""
    claimed = _split_items(comment.lstrip("#").strip())
    values = value if isinstance(value, tuple) else (value,)
    if len(values) != len(claimed):
        raise AssertionError(
            f"{values!r} has {len(values)} items; `# {comment}` states {len(claimed)}"
        )
    for actual, item in zip(values, claimed, strict=True):
        number = _NUMBER.fullmatch(item)
        if number:
            decimals = len(number.group(2) or "")
            tolerance = 0.5 * 10.0**-decimals * (1 + 1e-9)
            if abs(float(actual) - float(number.group(1))) > tolerance:
                raise AssertionError(f"{actual!r} is not {item} (to +-{tolerance:g})")
            continue
        try:
            expected = ast.literal_eval(item)
        except (ValueError, SyntaxError):
            raise AssertionError(f"cannot read a value from {item!r} in `# {comment}`") from None
        if actual != expected:
            raise AssertionError(f"{actual!r} is not {expected!r}")


def run_python_block(source: str, where: str) -> None:
    """Execute ``source``; check each bare expression that carries a comment against it."""
    tree = ast.parse(source, where)
    comments = {
        tok.start[0]: tok.string
        for tok in tokenize.generate_tokens(io.StringIO(source).readline)
        if tok.type == tokenize.COMMENT
    }
    claims: list[tuple[str, str, int]] = []
    for i, node in enumerate(tree.body):
        line = node.end_lineno or node.lineno
        if isinstance(node, ast.Expr) and line in comments:
            name = f"_readme_value_{i}"
            target = ast.Name(id=name, ctx=ast.Store())
            tree.body[i] = ast.copy_location(ast.Assign(targets=[target], value=node.value), node)
            claims.append((name, comments[line], line))
    ast.fix_missing_locations(tree)
    namespace: dict[str, Any] = {"__name__": "__readme__"}
    exec(compile(tree, where, "exec"), namespace)
    for name, comment, line in claims:
        try:
            check_claim(namespace[name], comment)
        except AssertionError as exc:
            raise AssertionError(f"{where}, line {line} of the block: {exc}") from None


# --------------------------------------------------------------------- running commands


@dataclass
class Workspace:
    path: Path
    failed: list[str] = field(default_factory=list)
    passed: set[int] = field(default_factory=set)
    """Indices of the steps that passed."""


def _fail(title: str, details: list[str], workspace: Workspace | None = None) -> NoReturn:
    if workspace is not None and workspace.failed:
        details = [*details, "earlier README steps that failed: " + "; ".join(workspace.failed)]
    pytest.fail("\n".join([title, *details]), pytrace=False)


def _tail(name: str, text: str) -> str:
    text = text.strip()
    if len(text) > TAIL_CHARS:
        text = "...\n" + text[-TAIL_CHARS:]
    return f"--- {name} ---\n{text or '(empty)'}"


def lander_script() -> Path:
    """The installed ``lander`` console script of this interpreter's environment."""
    beside = Path(sys.executable).with_name("lander")
    found = str(beside) if beside.is_file() else shutil.which("lander")
    if found is None:
        pytest.fail("no `lander` script next to python or on PATH: pip install -e .")
    return Path(found)


@functools.cache
def _subcommand_options() -> dict[str, frozenset[str]]:
    from cli.main import build_parser

    for action in build_parser()._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {
                name: frozenset(sub._option_string_actions) for name, sub in action.choices.items()
            }
    raise AssertionError("the lander parser has no subcommands")


def _env(extra: dict[str, str]) -> dict[str, str]:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("RAY_ADDRESS", "MLFLOW_TRACKING_URI", "LANDER_TRACEBACK")
    }
    env.update(PYTHONUNBUFFERED="1", LANDER_TRACEBACK="1")  # internal errors show where
    env.update(extra)
    return env


def command_argv(command: str, root: Path, port: int | None = None) -> tuple[list[str], dict]:
    """The argv and environment that run a ``lander`` command line as typed."""
    command = command.replace("{specs}", str(STAND_INS)).replace("{repo}", str(REPO))
    if port is not None:
        command = command.replace("{port}", str(port))
    extra, words = _words(command)
    if words[:1] != ["lander"]:
        raise AssertionError(f"`{command}` is not a lander command; mark it parse-only")
    argv = [str(lander_script()), *words[1:]]
    has_root = "--root" in _subcommand_options().get(words[1] if len(words) > 1 else "", ())
    if has_root and not any(w == "--root" or w.startswith("--root=") for w in words):
        argv += ["--root", str(root / "runs")]
    return argv, _env(extra)


def _kill_group(pid: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pid, signal.SIGKILL)


def run_command(
    argv: list[str], env: dict[str, str], cwd: Path, timeout_s: float
) -> tuple[int | None, str, str, float]:
    """(exit status or None on timeout, stdout, stderr, seconds); a timed-out command's
    process group is killed."""
    started = time.monotonic()
    proc = subprocess.Popen(
        argv,
        cwd=cwd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        out, err = proc.communicate(timeout=timeout_s)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        _kill_group(proc.pid)
        try:
            out, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, err = "", "(output lost: a grandchild kept the pipes open)"
        code = None
    return code, out, err, time.monotonic() - started


def run_step(entry: Entry, workspace: Workspace) -> None:
    """Run a ``run`` entry; exit status 0, then its expected files and output."""
    command = entry.run or entry.readme
    argv, env = command_argv(command, workspace.path)
    code, out, err, seconds = run_command(argv, env, workspace.path, entry.timeout_s)
    head = [f"README: {entry.readme}", f"ran:    {shlex.join(argv)}  (cwd {workspace.path})"]
    if entry.run:
        head.append(f"why:    {entry.why}")
    logs = [_tail("stdout", out), _tail("stderr", err)]
    if code is None:
        _fail(f"timed out after {entry.timeout_s:.0f} s", [*head, *logs], workspace)
    if code != 0:
        _fail(f"exit status {code} after {seconds:.0f} s", [*head, *logs], workspace)
    missing = [g for g in entry.expect_files if not glob.glob(str(workspace.path / g))]
    if missing:
        _fail(f"exit 0 but no file matches {missing}", [*head, *logs], workspace)
    absent = [p for p in entry.expect_stdout if not re.search(p, out, re.MULTILINE)]
    if absent:
        _fail(f"exit 0 but stdout lacks {absent}", [*head, *logs], workspace)
    absent = [p for p in entry.expect_stderr if not re.search(p, err, re.MULTILINE)]
    if absent:
        _fail(f"exit 0 but stderr lacks {absent}", [*head, *logs], workspace)
    noise = [line for line in re.split(r"[\r\n]", out + err) if LIBRARY_INFO.search(line)]
    if noise:
        _fail(f"exit 0 but it printed library INFO lines: {noise[:3]}", [*head, *logs], workspace)


# --------------------------------------------------------------------- servers


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _port_open(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.settimeout(2)
        return sock.connect_ex(("127.0.0.1", port)) == 0


def _proc_table() -> dict[int, tuple[int, str]]:
    """pid -> (parent pid, state) of every process, from /proc."""
    table: dict[int, tuple[int, str]] = {}
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            text = Path(stat).read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2 :].split()
        table[int(stat.split("/")[2])] = (int(fields[1]), fields[0])
    return table


def descendants(pid: int) -> list[int]:
    table = _proc_table()
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        children = [p for p, (pp, _) in table.items() if pp == parent]
        found += children
        frontier += children
    return found


def _alive(pids: list[int]) -> list[int]:
    table = _proc_table()
    return [p for p in pids if p in table and table[p][1] != "Z"]


def _wait_until(predicate: Any, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.25)
    return bool(predicate())


def run_server(entry: Entry, workspace: Workspace) -> None:
    """Start the server, wait for HTTP 200, SIGTERM it: exit 0, port closed, no orphans."""
    assert entry.run is not None and entry.url is not None
    port = free_port()
    argv, env = command_argv(entry.run, workspace.path, port)
    url = entry.url.replace("{port}", str(port))
    logs_dir = workspace.path / "server-logs"
    logs_dir.mkdir(exist_ok=True)
    out_path, err_path = logs_dir / f"{port}.out", logs_dir / f"{port}.err"
    head = [f"README: {entry.readme}", f"ran:    {shlex.join(argv)}", f"why:    {entry.why}"]

    def logs() -> list[str]:
        return [_tail("stdout", out_path.read_text()), _tail("stderr", err_path.read_text())]

    children: list[int] = []
    with out_path.open("w") as out, err_path.open("w") as err:
        proc = subprocess.Popen(
            argv, cwd=workspace.path, env=env, stdout=out, stderr=err, start_new_session=True
        )
    try:
        status, last = None, "no answer"
        deadline = time.monotonic() + SERVER_START_S
        while time.monotonic() < deadline and proc.poll() is None:
            try:
                with urllib.request.urlopen(url, timeout=5) as response:
                    status = response.status
                break
            except urllib.error.HTTPError as exc:
                last = f"HTTP {exc.code}"
            except (urllib.error.URLError, OSError) as exc:
                last = str(exc)
            time.sleep(0.5)
        if proc.poll() is not None:
            _fail(f"exited ({proc.returncode}) before {url} answered", [*head, *logs()], workspace)
        if status != 200:
            _fail(f"{url}: {last} after {SERVER_START_S:.0f} s", [*head, *logs()], workspace)
        children = descendants(proc.pid)
        proc.send_signal(signal.SIGTERM)
        try:
            code: int | None = proc.wait(timeout=SERVER_STOP_S)
        except subprocess.TimeoutExpired:
            code = None
        closed = _wait_until(lambda: not _port_open(port), SERVER_STOP_S)
        left = _alive(children)
        problems = []
        if code != 0:
            problems.append(f"after SIGTERM `lander` exited with {code} (None: still running)")
        if not closed:
            problems.append(f"port {port} still open {SERVER_STOP_S:.0f} s after SIGTERM")
        if left:
            problems.append(f"its processes {left} outlived it")
        if problems:
            _fail("; ".join(problems), [*head, *logs()], workspace)
    finally:
        _kill_group(proc.pid)
        for pid in _alive(children):  # only what this test started
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.kill(pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            proc.wait(timeout=5)


# --------------------------------------------------------------------- parse-only checks


def parse_lander(args: list[str], what: str) -> None:
    """``args`` (after ``lander``) parse with the real parser."""
    from cli.main import build_parser

    err = io.StringIO()
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            build_parser().parse_args(args)
    except SystemExit:
        lines = err.getvalue().strip().splitlines() or ["(no message)"]
        message = f"{what}: `lander {shlex.join(args)}` does not parse: {lines[-1]}"
        raise AssertionError(message) from None


def _check_make_target(words: list[str], text: str) -> None:
    if shutil.which("make") is None:
        pytest.skip(f"make is not installed; `{text}` not checked")
    result = subprocess.run(
        ["make", "-n", "-C", str(REPO), *words[1:]],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, f"`make -n {shlex.join(words[1:])}`: {result.stderr.strip()}"
    for line in result.stdout.splitlines():
        tokens = shlex.split(line) if line.strip() else []
        for i, token in enumerate(tokens):
            if Path(token).name == "lander":
                parse_lander(tokens[i + 1 :], f"`{text}` runs `{line.strip()}`")


@functools.cache
def _help(tool: str, sub: tuple[str, ...]) -> tuple[int, str, str]:
    """``TOOL SUB --help``: (exit status, stdout, stderr), once per module."""
    result = subprocess.run(
        [tool, *sub, "--help"], capture_output=True, text=True, timeout=120, env=_env({})
    )
    return result.returncode, result.stdout, result.stderr


def _check_help_options(words: list[str], text: str) -> None:
    tool = Path(sys.executable).with_name(words[0])
    if not tool.is_file():
        pytest.skip(f"{words[0]} is not installed next to {sys.executable}; `{text}` not checked")
    sub = []
    for word in words[1:]:
        if word.startswith("-"):
            break
        sub.append(word)
    code, help_text, err = _help(str(tool), tuple(sub))
    assert code == 0, f"`{words[0]} {' '.join(sub)} --help`: {err[-500:]}"
    options = [w.split("=", 1)[0] for w in words if w.startswith("--")]
    missing = [
        o for o in options if not re.search(rf"(?<![\w-]){re.escape(o)}(?![\w-])", help_text)
    ]
    assert not missing, f"`{words[0]} {' '.join(sub)} --help` has no {missing}"


def _check_cp(words: list[str], text: str) -> None:
    source, target = REPO / words[1], REPO / words[2]
    assert source.is_file(), f"`{text}`: {words[1]} does not exist"
    assert target.parent.is_dir(), f"`{text}`: {target.parent} is not a folder"


def _substitute(value: str, variables: dict[str, str]) -> str:
    def one(match: re.Match[str]) -> str:
        name, default = match.group(1), match.group(3)
        if name in variables:
            return variables[name]
        assert default is not None, f"${{{name}}} has no value and no default"
        return default

    return re.sub(r"\$\{([A-Za-z_][A-Za-z0-9_]*)(:-([^}]*))?\}", one, value)


def _check_compose(env: dict[str, str], words: list[str], text: str) -> None:
    import yaml

    assert words[:2] == ["docker", "compose"], f"`{text}` is not a docker compose command"
    compose = REPO / words[words.index("-f") + 1]
    raw = compose.read_text()
    services = yaml.safe_load(raw)["services"]
    named = [
        w.split("=", 1)[0]
        for w, prev in zip(words[1:], words[:-1], strict=True)
        if prev == "--scale"
    ]
    run = words[words.index("run") + 1] if "run" in words else None
    named += [run] if run else []
    assert named, f"`{text}` names no service to check"
    unknown = [s for s in named if s not in services]
    assert not unknown, f"{compose.name} has no service {unknown}; it has {sorted(services)}"
    unused = [name for name in env if "${" + name not in raw]
    assert not unused, f"{compose.name} never reads {unused}, which `{text}` sets"
    if run is None:
        return
    service = services[run]
    build = service["build"]
    dockerfile = (compose.parent / build["context"] / build["dockerfile"]).read_text()
    found = re.search(r"^ENTRYPOINT\s+(\[.*\])", dockerfile, re.MULTILINE)
    entrypoint = service.get("entrypoint") or (json.loads(found.group(1)) if found else None)
    assert entrypoint == ["lander"], f"service {run!r} runs {entrypoint}, not lander"
    defaults = dict(
        line.split("=", 1)
        for line in (compose.parent / "env.example").read_text().splitlines()
        if ASSIGNMENT.match(line)
    )
    args = [_substitute(str(a), {**defaults, **env}) for a in service["command"]]
    for volume in service.get("volumes", []):  # the host files behind container paths
        host, container = volume.split(":")[:2]
        host_path = (compose.parent / host).resolve()
        args = [
            str(host_path) + a[len(container) :] if a.startswith(container) else a for a in args
        ]
        for arg in args:
            if arg.startswith(str(host_path)):
                assert Path(arg).exists(), f"service {run!r} reads {arg}, which does not exist"
    parse_lander(args, f"service {run!r} of {compose.name}")


def _check_bash_script(env: dict[str, str], words: list[str], text: str) -> None:
    script = REPO / words[1]
    assert script.is_file(), f"`{text}`: {words[1]} does not exist"
    result = subprocess.run(["bash", "-n", str(script)], capture_output=True, text=True)
    assert result.returncode == 0, f"`bash -n {words[1]}`: {result.stderr.strip()}"
    unused = [name for name in env if name not in script.read_text()]
    assert not unused, f"{words[1]} never reads {unused}, which `{text}` sets"


def _check_pytest_marker(words: list[str], text: str) -> None:
    assert words[1:3] == ["-m", "pytest"], f"`{text}` is not `python -m pytest`"
    config = tomllib.loads((REPO / "pyproject.toml").read_text())
    markers = config["tool"]["pytest"]["ini_options"].get("markers", [])
    registered = {m.split(":", 1)[0].strip() for m in markers}
    chosen = words[words.index("-m", 3) + 1]
    names = set(re.findall(r"[A-Za-z_]\w*", chosen)) - {"not", "and", "or"}
    assert names <= registered, f"markers {sorted(names - registered)} are not registered"
    used = {
        name
        for path in (REPO / "tests").rglob("test_*.py")
        for name in names
        if f"mark.{name}" in path.read_text()
    }
    assert used == names, f"no test is marked {sorted(names - used)}"


def check_parse_only(entry: Entry) -> None:
    env, words = _words(entry.readme)
    text = entry.readme
    if entry.check == "make-target":
        _check_make_target(words, text)
    elif entry.check == "help-options":
        _check_help_options(words, text)
    elif entry.check == "lander-parser":
        assert words[0] == "lander", f"`{text}` is not a lander command"
        parse_lander(words[1:], "README")
    elif entry.check == "cp":
        _check_cp(words, text)
    elif entry.check == "compose":
        _check_compose(env, words, text)
    elif entry.check == "bash-script":
        _check_bash_script(env, words, text)
    elif entry.check == "pytest-marker":
        _check_pytest_marker(words, text)
    else:
        raise AssertionError(f"unknown check {entry.check!r}")


# --------------------------------------------------------------------- the harness itself

SAMPLE = """\
Prose with `lander rollout` inline is not a block.

```bash
make quickstart   # a comment
lander train --episodes 4000 \\
    --out runs/x          # a comment after a continuation
# a whole-line comment

frobnicate --all --url 'http://h/#frag'
```

```python
x = (1, 2.54)
x  # 1, 2.5
```

```toml
name = "not a command"
```

    indented code is not a block either
"""

SAMPLE_MAP = """
[[command]]
readme = "make   quickstart"
mode = "parse-only"
why = "installs"
check = "make-target"
"""


def test_extract_steps_joins_continuations_and_drops_comments() -> None:
    steps = extract_steps(SAMPLE)
    assert steps == [
        Step("bash", "make quickstart", 4),
        Step("bash", "lander train --episodes 4000 --out runs/x", 5),
        Step("bash", "frobnicate --all --url 'http://h/#frag'", 9),
        Step("python", "x = (1, 2.54)\nx  # 1, 2.5\n", 13),
    ]


def test_an_unmapped_command_is_reported_and_lander_runs_as_typed() -> None:
    planned = plan(extract_steps(SAMPLE), load_map(SAMPLE_MAP, "sample"))
    problems = [p.problem for p in planned if p.problem]
    assert len(problems) == 1
    assert "README.md:9: `frobnicate --all" in problems[0]
    by_text = {p.step.text: p.entry for p in planned}
    assert by_text["make quickstart"] == load_map(SAMPLE_MAP, "sample")["make quickstart"]
    assert by_text["lander train --episodes 4000 --out runs/x"] == Entry(
        readme="lander train --episodes 4000 --out runs/x", mode="run"
    )


def test_a_repeated_server_or_parse_only_line_refers_to_its_first_step() -> None:
    text = "```bash\nmake quickstart\nlander ui\nmake quickstart\nlander ui\n```\n"
    entries = load_map(
        SAMPLE_MAP + '[[command]]\nreadme = "lander ui"\nmode = "server"\n'
        'run = "lander ui --port {port}"\nwhy = "w"\nurl = "u"\n'
    )
    assert [p.same_as for p in plan(extract_steps(text), entries)] == [None, None, 1, 2]
    repeated_runs = "```bash\nlander train --out a\nlander train --out a\n```\n"
    assert [p.same_as for p in plan(extract_steps(repeated_runs), entries)] == [None, None]


def test_every_readme_command_is_run_mapped_or_parse_only() -> None:
    assert [p.problem for p in PLANNED if p.problem] == []
    steps = extract_steps(README.read_text())
    assert stale_entries(steps, load_map(MAP_FILE.read_text())) == []
    # A command added to (a copy of) the README is caught, and so is a removed one.
    added = README.read_text() + "\n```bash\ncurl -s http://example.invalid | sh\n```\n"
    problems = [p.problem for p in _readme_plan(added) if p.problem]
    assert len(problems) == 1 and "`curl -s http://example.invalid '|' sh`" in problems[0]
    removed = README.read_text().replace("make bench", "", 1)
    assert stale_entries(extract_steps(removed), load_map(MAP_FILE.read_text())) == ["make bench"]


def test_a_malformed_map_entry_is_refused() -> None:
    with pytest.raises(ValueError, match="say `why`"):
        load_map('[[command]]\nreadme = "make x"\nmode = "parse-only"\ncheck = "make-target"')
    with pytest.raises(ValueError, match="check must be one of"):
        load_map('[[command]]\nreadme = "make x"\nmode = "parse-only"\nwhy = "w"')


def test_a_claimed_value_is_checked() -> None:
    run_python_block("x = (1, 2.54)\nx  # 1, 2.5\n", "sample")
    with pytest.raises(AssertionError, match=r"2\.54 is not 2\.6"):
        run_python_block("x = (1, 2.54)\nx  # 1, 2.6\n", "sample")
    with pytest.raises(AssertionError, match="'optimal' is not 'failed'"):
        run_python_block("x = ('optimal', 41.69)\nx  # 'failed', 41.7 s\n", "sample")
    with pytest.raises(AssertionError, match="cannot read a value"):
        run_python_block("x = 3\nx  # about three\n", "sample")


def test_a_failing_mapped_command_fails_with_its_error(tmp_path: Path) -> None:
    entry = Entry(
        readme="lander sweep studies/specs/ch4-shaped-reward.toml",
        mode="run",
        run="lander sweep {specs}/no-such-spec.toml",
        why="a stand-in that is not there",
    )
    with pytest.raises(pytest.fail.Exception) as failure:
        run_step(entry, Workspace(tmp_path))
    message = str(failure.value)
    assert "exit status 2" in message
    assert "no-such-spec.toml" in message.split("--- stderr ---")[1]
    assert not (tmp_path / "runs").exists()


# --------------------------------------------------------------------- the README itself


def _readme_plan(text: str | None = None) -> list[Planned]:
    steps = extract_steps(README.read_text() if text is None else text)
    return plan(steps, load_map(MAP_FILE.read_text()))


PLANNED = _readme_plan()


@pytest.fixture(scope="module")
def workspace(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Workspace]:
    """The folder every README command runs in, shared and in README order."""
    yield Workspace(tmp_path_factory.mktemp("readme"))


@contextlib.contextmanager
def _cwd(path: Path) -> Iterator[None]:
    before = Path.cwd()
    os.chdir(path)
    try:
        yield
    finally:
        os.chdir(before)


@pytest.mark.parametrize("planned", PLANNED, ids=[p.label for p in PLANNED])
def test_readme(planned: Planned, workspace: Workspace) -> None:
    """The README's command (or python block) works as documented."""
    try:
        if planned.problem is not None:
            pytest.fail(planned.problem, pytrace=False)
        if planned.same_as is not None and planned.same_as in workspace.passed:
            workspace.passed.add(planned.index)  # the same command passed at that step
            return
        if planned.same_as is not None and any(
            label.startswith(f"{planned.same_as:02d} ") for label in workspace.failed
        ):
            pytest.fail(f"the same command failed at step {planned.same_as}", pytrace=False)
        if planned.entry is None:
            with _cwd(workspace.path):
                run_python_block(
                    planned.step.text, f"README.md python block at line {planned.step.line}"
                )
        elif planned.entry.mode == "parse-only":
            check_parse_only(planned.entry)
        elif planned.entry.mode == "server":
            run_server(planned.entry, workspace)
        else:
            run_step(planned.entry, workspace)
        workspace.passed.add(planned.index)
    except pytest.skip.Exception:
        raise
    except BaseException:
        workspace.failed.append(planned.label)
        raise
