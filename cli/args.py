"""Argument types of the ``lander`` command: each rejects bad input with one line.

argparse turns the ``ArgumentTypeError`` into ``lander CMD: error: argument --X: ...``
with exit status 2, before any work starts or any file is written.
"""

from __future__ import annotations

import argparse
import tempfile
from collections.abc import Callable
from pathlib import Path


def int_at_least(minimum: int) -> Callable[[str], int]:
    """An integer type that accepts ``minimum`` and above."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"{value} is not allowed; it must be >= {minimum}")
        return value

    parse.__name__ = f"int>={minimum}"
    return parse


positive_int = int_at_least(1)
nonnegative_int = int_at_least(0)


def port(text: str) -> int:
    """A TCP port, 1-65535."""
    value = int_at_least(1)(text)
    if value > 65535:
        raise argparse.ArgumentTypeError(f"{value} is not a port; allowed: 1-65535")
    return value


def http_url(text: str) -> str:
    """An ``http://`` or ``https://`` URL with a host (a trailing ``/`` dropped)."""
    from urllib.parse import urlsplit

    parts = urlsplit(text)
    if parts.scheme not in ("http", "https") or not parts.hostname:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an http(s) URL with a host, e.g. http://127.0.0.1:5000"
        )
    return text.rstrip("/")


def existing_file(text: str) -> Path:
    """A path that must name an existing file."""
    path = Path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; allowed: a file")
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"{text}: no such file")
    return path


def spec_path(text: str) -> Path:
    """A study spec: a TOML file, or the bare name of one shipped with the package
    (``ch4-shaped-reward.toml``), which an installed copy has no folder of its own for.
    A file of that name in the current folder comes first."""
    path = Path(text)
    if path.exists() or path.name != text or not text.endswith(".toml"):
        return path
    from studies.spec_files import bundled_spec

    shipped = bundled_spec(text)
    return shipped if shipped.is_file() else path


def _path(text: str) -> Path:
    """A path option's value; an empty one, which would silently mean the current folder,
    is refused."""
    if not text.strip():
        raise argparse.ArgumentTypeError(f"{text!r} is empty; allowed: a path")
    return Path(text)


def _check_writable(text: str, folder: Path) -> None:
    """The nearest existing ancestor of ``folder`` must be a folder (missing ones are made)
    that this user can write into: probed by making and removing an empty folder there,
    so that a refusal comes now rather than after the work."""
    folder = folder.resolve()
    while not folder.exists():
        folder = folder.parent
    if not folder.is_dir():
        raise argparse.ArgumentTypeError(f"{text}: {folder} is not a folder")
    try:
        with tempfile.TemporaryDirectory(dir=folder, prefix=".lander-probe-"):
            pass
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise argparse.ArgumentTypeError(
            f"{text} cannot be written ({reason} in {folder}); allowed: a folder you can write"
        ) from None


def output_dir(text: str) -> Path:
    """A folder to write into: it may exist as a folder, never as a file."""
    path = _path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} exists and is not a folder")
    _check_writable(text, path)
    return path


def root_folder(text: str) -> Path:
    """A folder of stores (``--root``): made if missing, never a file."""
    path = _path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(
            f"{text} exists and is not a folder; allowed: a folder (made if missing)"
        )
    return path  # not probed for writing: read-only commands take a --root too


def output_file(text: str) -> Path:
    """A file to write: it may exist as a file, never as a folder."""
    path = _path(text)
    if path.is_dir():
        raise argparse.ArgumentTypeError(f"{text} is a folder; give a file name")
    _check_writable(text, path.resolve().parent)  # the file itself may exist
    return path


def markdown_file(text: str) -> Path:
    """A markdown file to write (``.md``): it may exist as a file, never as a folder."""
    path = output_file(text)
    if path.suffix.lower() != ".md":
        raise argparse.ArgumentTypeError(
            f"{text}: suffix {path.suffix or '(none)'!r} is not .md; allowed: a .md file"
        )
    return path


__all__ = [
    "existing_file",
    "int_at_least",
    "markdown_file",
    "nonnegative_int",
    "output_dir",
    "output_file",
    "port",
    "positive_int",
    "root_folder",
]


MAX_SEEDS = 10_000
"""The most seeds one option may name (a mistyped range would otherwise fill the memory)."""


def check_seed_ranges(text: str, ranges: list[tuple[int, int]]) -> None:
    """Refuse (ValueError) a range ``low-high`` of ``text`` that ends below its start, and
    more than :data:`MAX_SEEDS` seeds in all."""
    for low, high in ranges:
        if high < low:
            raise ValueError(
                f"{text!r}: the range {low}-{high} ends below its start; "
                f"allowed: LOW-HIGH with LOW <= HIGH, e.g. {high}-{low}"
            )
    count = sum(high - low + 1 for low, high in ranges)
    if count > MAX_SEEDS:
        raise ValueError(f"{text!r}: {count} seeds; allowed: at most {MAX_SEEDS}")
