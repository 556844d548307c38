"""Where an artefact came from: this checkout's git commit and the package version (no network)."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def git_commit(repo: Path = REPO) -> str:
    """``git rev-parse HEAD`` of ``repo`` (local only); ``unknown`` outside a checkout of this
    project (an installed package has no pyproject.toml above it) or without git."""
    if not (repo / "pyproject.toml").is_file():
        return "unknown"
    env = {**os.environ, "GIT_TERMINAL_PROMPT": "0", "GIT_OPTIONAL_LOCKS": "0"}
    try:
        res = subprocess.run(
            ["git", "-C", str(repo), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=10,
            env=env,
            check=False,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    sha = res.stdout.strip()
    return sha if res.returncode == 0 and len(sha) in (40, 64) else "unknown"


def package_version() -> str:
    """The installed ``twopoint`` distribution's version (``unknown`` if not installed)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("twopoint")
    except PackageNotFoundError:
        return "unknown"
