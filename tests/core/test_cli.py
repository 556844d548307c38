"""The console script lists its commands and rejects unknown ones."""

import re
import subprocess
from pathlib import Path

from cli_helpers import twopoint


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return twopoint(None, *args)


README = Path(__file__).resolve().parents[2] / "README.md"


def _readme_commands() -> set[str]:
    """The commands of the README's command table: the words of each row's ``twopoint ...``
    before its first argument."""
    found = set()
    for ln in README.read_text().splitlines():
        if ln.startswith("| `twopoint "):
            words = ln.split("`")[1].split()[1:]
            found.add(" ".join(w for w in words[:2] if re.fullmatch(r"[a-z-]+", w)))
    return found


def test_help_lists_what_the_readme_documents() -> None:
    """Checked against the README (what users read), not the table --help prints from."""
    out = _run("--help")
    assert out.returncode == 0
    listed = {ln[2:25].strip() for ln in out.stdout.splitlines() if ln.startswith("  ")}
    documented = _readme_commands()
    assert len(documented) >= 15
    assert documented <= listed, documented - listed


def test_unknown_command_fails() -> None:
    out = _run("fly")
    assert out.returncode == 2
    assert "unknown command 'fly'" in out.stderr
