"""The path argument types of cli/args.py: what each accepts and what it refuses."""

from __future__ import annotations

import argparse

import pytest

from cli.args import output_dir, output_file


def test_an_output_file_that_exists_is_accepted_so_a_command_can_be_run_again(tmp_path):
    existing = tmp_path / "runs" / "demos.npz"
    existing.parent.mkdir()
    existing.write_bytes(b"earlier run")
    assert output_file(str(existing)) == existing


def test_an_output_file_in_folders_yet_to_be_made_is_accepted(tmp_path):
    target = tmp_path / "a" / "b" / "table.md"
    assert output_file(str(target)) == target
    assert not (tmp_path / "a").exists()  # nothing is made before the work


def test_an_output_file_under_a_file_or_naming_a_folder_is_refused(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="is not a folder"):
        output_file(str(blocker / "table.md"))
    with pytest.raises(argparse.ArgumentTypeError, match="is a folder; give a file name"):
        output_file(str(tmp_path))


def test_an_output_folder_that_is_a_file_is_refused(tmp_path):
    blocker = tmp_path / "blocker"
    blocker.write_text("")
    with pytest.raises(argparse.ArgumentTypeError, match="exists and is not a folder"):
        output_dir(str(blocker))
