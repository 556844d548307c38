"""``twopoint <command> --help`` shows the config groups that command composes, and no others."""

from __future__ import annotations

import re

import pytest
from cli_helpers import twopoint


def _groups(text: str) -> dict[str, list[str]]:
    """``group: a, b (default)`` lines of the help's group section."""
    section = text.split("config groups (group=option):", 1)
    if len(section) == 1:
        return {}
    out = {}
    for line in section[1].splitlines():
        m = re.match(r"^  (\S+): (.+)$", line)
        if not m:
            if out:
                break
            continue
        out[m[1]] = [o.strip() for o in m[2].split(",")]
    return out


@pytest.mark.parametrize(
    ("command", "has", "lacks"),
    [
        (["replay"], set(), {"trainer", "data", "callbacks", "sensors", "model", "world"}),
        (["localize"], {"sensors"}, {"trainer", "model", "controller", "world"}),
        (["train"], {"trainer", "model", "data", "callbacks", "logger"}, {"sensors", "world"}),
    ],
)
def test_help_lists_only_the_groups_the_command_composes(
    command: list[str], has: set[str], lacks: set[str]
) -> None:
    res = twopoint(None, *command, "--help")
    assert res.returncode == 0, res.stderr
    groups = _groups(res.stdout)
    assert has <= set(groups), res.stdout
    assert not (lacks & set(groups)), res.stdout
    if "sensors" in has:
        assert "autorally (default)" in groups["sensors"]
    assert "bag:" in res.stdout or "data:" in res.stdout  # the config itself follows
