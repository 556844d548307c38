"""The console script lists its commands and rejects unknown ones."""

import subprocess

from cli_helpers import twopoint

from twopoint.cli import COMMANDS


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, *args)


def test_help_lists_every_command() -> None:
    out = _run("--help")
    assert out.returncode == 0
    for name in COMMANDS:
        assert name in out.stdout


def test_unknown_command_fails() -> None:
    out = _run("fly")
    assert out.returncode == 2
    assert "unknown command 'fly'" in out.stderr
