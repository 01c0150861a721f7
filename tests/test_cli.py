from __future__ import annotations

import subprocess
import sys

import pytest

from sttrack.cli import COMMANDS, cli, main

# DESIGN §4 fixes these names; README adds tune, experiment and view.
DESIGN_COMMANDS = ("simulate", "stats", "track", "eval", "train", "demo", "import-waymo",
                   "export-waymo")
README_COMMANDS = ("tune", "experiment", "view")


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sttrack.cli", *args], capture_output=True,
                          text=True, check=False)


def test_every_documented_command_is_installed():
    assert set(COMMANDS) == {*DESIGN_COMMANDS, *README_COMMANDS}
    assert sorted(cli.list_commands(None)) == sorted(COMMANDS)  # type: ignore[arg-type]


def test_help_lists_installed_commands():
    out = run_cli("--help")
    assert out.returncode == 0
    listed = out.stdout.split("Commands:", 1)[1].split()
    for name in COMMANDS:
        assert name in listed, name


def test_unknown_flag_is_one_line_error():
    out = run_cli("--bogus")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "No such option" in out.stderr


def test_unknown_command_is_one_line_error():
    out = run_cli("trak")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "No such command 'trak'" in out.stderr


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_installed_command_has_help(name, capsys):
    assert main([name, "--help"]) is None
    out = capsys.readouterr().out
    assert out.startswith("Usage: ") and f" {name} " in out.splitlines()[0] + " "
    assert "--help" in out
