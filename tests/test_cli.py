from __future__ import annotations

import subprocess
import sys

import pytest

from sttrack.cli import COMMANDS, cli, main


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sttrack.cli", *args], capture_output=True,
                          text=True, check=False)


def test_help_lists_installed_commands():
    out = run_cli("--help")
    assert out.returncode == 0
    assert "Commands" in out.stdout or not any(cli.list_commands(None))  # type: ignore[arg-type]


def test_unknown_flag_is_one_line_error():
    out = run_cli("--bogus")
    assert out.returncode == 2
    assert out.stderr.strip().count("\n") == 0
    assert "No such option" in out.stderr


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_installed_command_has_help(name, capsys):
    if name not in cli.list_commands(None):  # type: ignore[arg-type]
        pytest.skip(f"{name} not built yet")
    assert main([name, "--help"]) is None
    assert "Usage:" in capsys.readouterr().out
