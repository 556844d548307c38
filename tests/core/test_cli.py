"""The console script lists its commands and rejects unknown ones."""

import subprocess
import sys

from twopoint.cli import COMMANDS


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "twopoint.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_help_lists_every_command() -> None:
    out = _run("--help")
    assert out.returncode == 0
    for name in COMMANDS:
        assert name in out.stdout


def test_unknown_command_fails() -> None:
    out = _run("fly")
    assert out.returncode == 2
    assert "unknown command 'fly'" in out.stderr
