"""The domain docs (docs/) against the code, and no citation of files users do not have.

docs/decisions.md names every configuration field behind a decision as
``Class.field``, default ``value`` (in backticks); the tests parse those pairs and compare
each with the real class's default, so a doc that drifts from the code fails here.
"""

from __future__ import annotations

import ast
import dataclasses
import importlib
import re
from pathlib import Path
from typing import Any

import pytest
from pydantic import BaseModel
from pydantic_core import PydanticUndefined

from agents.config import DQNConfig
from agents.eqlm_agent import EQLMConfig
from agents.sb3_agents import PPOConfig, SB3DQNConfig
from lander.config import EnvConfig
from lander.guidance.problem import GuidanceConfig
from studies.eqlm_grid import EQLMSpec, GridSpec, PretrainSpec
from studies.spec import BootstrapSpec, ParallelSpec, SamplerSpec, StudySpec

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
DECISIONS = DOCS / "decisions.md"

#: The configuration classes a doc may name, by the name it uses.
CLASSES: dict[str, type] = {
    c.__name__: c
    for c in (
        EnvConfig,
        DQNConfig,
        EQLMConfig,
        GuidanceConfig,
        PPOConfig,
        SB3DQNConfig,
        StudySpec,
        BootstrapSpec,
        SamplerSpec,
        ParallelSpec,
        GridSpec,
        EQLMSpec,
        PretrainSpec,
    )
}

FIELD_DEFAULT = re.compile(r"`([A-Z][A-Za-z0-9]*)\.([a-z_][a-z0-9_]*)`, default `([^`]*)`")

# Built from pieces so that this file does not contain what it forbids.
FORBIDDEN = ("..".__add__("/shared"), "shared/".__add__("SPEC"), "SPEC".__add__(" \u00a7"))
SKIP_DIRS = {
    ".git",
    ".venv",
    "__pycache__",
    ".pytest_cache",
    ".mypy_cache",
    ".ruff_cache",
    "runs",
    "mlruns",
    "build",
    "dist",
    "test-artifacts",
}


def field_defaults(text: str) -> list[tuple[str, str, str]]:
    """Every (class, field, default text) written as `Class.field`, default `value`."""
    return FIELD_DEFAULT.findall(text)


def _default_of(cls: type, name: str) -> Any:
    """The declared default of a dataclass field or pydantic model field (KeyError if none)."""
    if dataclasses.is_dataclass(cls):
        for f in dataclasses.fields(cls):
            if f.name == name:
                if f.default is not dataclasses.MISSING:
                    return f.default
                if f.default_factory is not dataclasses.MISSING:
                    return f.default_factory()
                raise KeyError(f"{cls.__name__}.{name} has no default")
        raise KeyError(f"{cls.__name__} has no field {name!r}")
    assert issubclass(cls, BaseModel), cls
    if name not in cls.model_fields:
        raise KeyError(f"{cls.__name__} has no field {name!r}")
    info = cls.model_fields[name]
    if info.default is not PydanticUndefined:
        return info.default
    if info.default_factory is not None:
        return info.default_factory()  # type: ignore[call-arg]
    raise KeyError(f"{cls.__name__}.{name} has no default")


def _same(a: Any, b: Any) -> bool:
    """Equal values of the same types (4 is not 4.0; tuples element by element)."""
    if isinstance(a, tuple | list) and isinstance(b, tuple | list):
        return type(a) is type(b) and len(a) == len(b) and all(map(_same, a, b))
    return type(a) is type(b) and a == b


def check_field_defaults(pairs: list[tuple[str, str, str]]) -> list[str]:
    """One line per pair whose class, field or default does not match the code."""
    problems = []
    for cls_name, name, text in pairs:
        where = f"{cls_name}.{name}"
        if cls_name not in CLASSES:
            problems.append(f"{where}: unknown class; known: {sorted(CLASSES)}")
            continue
        try:
            documented = ast.literal_eval(text)
        except (ValueError, SyntaxError):
            problems.append(f"{where}: default `{text}` is not a Python literal")
            continue
        try:
            actual = _default_of(CLASSES[cls_name], name)
        except KeyError as exc:
            problems.append(f"{where}: {exc.args[0]}")
            continue
        if not _same(documented, actual):
            problems.append(f"{where}: the doc says {documented!r}, the code has {actual!r}")
    return problems


def decision_sections(text: str) -> dict[str, str]:
    """The ``### D<n>. title`` sections of decisions.md, by title line."""
    parts = re.split(r"^(### D\d+\..*)$", text, flags=re.M)
    return {parts[i].strip(): parts[i + 1] for i in range(1, len(parts) - 1, 2)}


# ----------------------------------------------------------------- decisions.md


def test_every_field_in_decisions_has_the_documented_default():
    pairs = field_defaults(DECISIONS.read_text())
    assert len(pairs) >= 40, f"only {len(pairs)} `Class.field`, default `value` pairs parsed"
    assert check_field_defaults(pairs) == []


def test_every_decision_names_its_field_or_says_none():
    sections = decision_sections(DECISIONS.read_text())
    assert len(sections) >= 30, sorted(sections)
    for title, body in sections.items():
        lines = [ln for ln in body.splitlines() if ln.startswith("**Field:**")]
        assert len(lines) == 1, f"{title}: needs exactly one **Field:** line, has {len(lines)}"
        line = lines[0]
        assert line.startswith("**Field:** none") or field_defaults(line), (
            f"{title}: the **Field:** line names no `Class.field`, default `value`: {line}"
        )


@pytest.mark.parametrize(
    ("good", "bad", "fragment"),
    [
        (
            "`EnvConfig.substeps`, default `4`",
            "`EnvConfig.substeps`, default `5`",
            "EnvConfig.substeps: the doc says 5, the code has 4",
        ),
        (
            "`EnvConfig.substeps`, default `4`",
            "`EnvConfig.substeps`, default `4.0`",
            "EnvConfig.substeps: the doc says 4.0",
        ),
        (
            '`GuidanceConfig.tz_constraint`, default `"thesis"`',
            '`GuidanceConfig.tz_constraint`, default `"lossless"`',
            "GuidanceConfig.tz_constraint: the doc says 'lossless'",
        ),
        (
            '`BootstrapSpec.method`, default `"BCa"`',
            '`BootstrapSpec.method`, default `"percentile"`',
            "BootstrapSpec.method: the doc says 'percentile'",
        ),
        (
            "`DQNConfig.replay_capacity`, default `100000`",
            "`DQNConfig.replay_capacity_n`, default `100000`",
            "DQNConfig has no field 'replay_capacity_n'",
        ),
        (
            "`EnvConfig.n_levels`, default `(3, 3, 3)`",
            "`EnvConfig.n_levels`, default `(3, 3)`",
            "EnvConfig.n_levels: the doc says (3, 3)",
        ),
    ],
)
def test_a_broken_copy_of_decisions_fails_the_check(good, bad, fragment):
    text = DECISIONS.read_text()
    assert good in text
    problems = check_field_defaults(field_defaults(text.replace(good, bad, 1)))
    assert len(problems) == 1 and fragment in problems[0], problems


# ------------------------------------------------------------------- all of docs/


def _backticked(text: str) -> list[str]:
    return re.findall(r"`([^`\n]+)`", text)


def _source_text() -> str:
    files = [
        p for d in ("lander", "agents", "studies", "dashboards") for p in (ROOT / d).rglob("*")
    ]
    return "\n".join(p.read_text() for p in files if p.suffix in (".py", ".toml"))


def _resolve(dotted: str) -> bool:
    """Whether ``pkg.module.name[.attr]`` names a real module attribute."""
    parts = dotted.split(".")
    for cut in range(len(parts), 0, -1):
        try:
            obj: Any = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        try:
            for attr in parts[cut:]:
                obj = getattr(obj, attr)
        except AttributeError:
            return False
        return True
    return False


def unknown_names(text: str, source: str) -> list[str]:
    """Backticked names in ``text`` that the code does not define."""
    bad = []
    for token in _backticked(text):
        token = token.removesuffix("(...)").removesuffix("()")
        head = token.split(".", 1)[0]
        if re.fullmatch(r"[A-Z][A-Za-z0-9]*\.[a-z_][a-z0-9_]*", token) and head in CLASSES:
            if not hasattr(CLASSES[head], token.split(".")[1]) and token.split(".")[1] not in (
                getattr(CLASSES[head], "model_fields", {})
            ):
                bad.append(token)
        elif re.fullmatch(r"(lander|agents|studies|dashboards)(\.\w+)+", token):
            if not _resolve(token):
                bad.append(token)
        elif re.fullmatch(r"[a-z][a-z0-9]*(_[a-z0-9]+)+", token) and token not in source:
            bad.append(token)
    return bad


def test_docs_name_only_fields_and_functions_that_exist():
    source = _source_text()
    pages = sorted(DOCS.glob("*.md"))
    assert {p.name for p in pages} >= {
        "README.md",
        "environment.md",
        "agents.md",
        "guidance.md",
        "studies.md",
        "decisions.md",
    }
    bad = {p.name: unknown_names(p.read_text(), source) for p in pages}
    assert {k: v for k, v in bad.items() if v} == {}


def test_unknown_names_are_caught():
    source = _source_text()
    text = (
        "`EnvConfig.tmax_xy_n` `EnvConfig.tmax_lateral_n` `lander.guidance.solve_min_fuel` "
        "`lander.guidance.solve_max_fuel` `handover_altitude_m` `handover_height_m`"
    )
    assert unknown_names(text, source) == [
        "EnvConfig.tmax_lateral_n",
        "lander.guidance.solve_max_fuel",
        "handover_height_m",
    ]


def test_docs_cite_the_thesis_by_reference_and_give_equation_numbers():
    for page in sorted(DOCS.glob("*.md")):
        text = " ".join(page.read_text().split())
        assert 'Wilson (2025), "Can Spacecraft Think?", PhD thesis' in text, page.name
        assert "thesis.txt" not in text, page.name
    for name in ("environment.md", "agents.md", "guidance.md", "studies.md"):
        assert re.search(r"\(\d\.\d+\)|Eq\. \d\.\d+", (DOCS / name).read_text()), name


# ---------------------------------------------------------- citations of files users lack


def citing_files(root: Path) -> list[str]:
    """``path:line: pattern`` for every line under ``root`` citing files users lack."""
    hits = []
    for path in sorted(root.rglob("*")):
        rel = path.relative_to(root)
        if any(part in SKIP_DIRS or part.endswith(".egg-info") for part in rel.parts):
            continue
        if not path.is_file():
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue  # binary files cannot cite anything a reader would follow
        for number, line in enumerate(text.splitlines(), 1):
            for pattern in FORBIDDEN:
                if pattern in line:
                    hits.append(f"{rel}:{number}: {pattern}")
    return hits


def test_no_file_cites_the_developers_shared_folder():
    assert citing_files(ROOT) == []


def test_a_citation_is_found(tmp_path):
    (tmp_path / "pkg").mkdir()
    (tmp_path / "pkg" / "mod.py").write_text(f'"""See {FORBIDDEN[0]}/thesis.txt."""\n')
    (tmp_path / "notes.md").write_text(f"one\nas {FORBIDDEN[2]}2 says\n")
    (tmp_path / ".venv").mkdir()
    (tmp_path / ".venv" / "x.py").write_text(FORBIDDEN[1])
    (tmp_path / "blob.bin").write_bytes(b"\xff\xfe" + FORBIDDEN[1].encode())
    assert citing_files(tmp_path) == [
        f"notes.md:2: {FORBIDDEN[2]}",
        f"pkg/mod.py:1: {FORBIDDEN[0]}",
    ]
