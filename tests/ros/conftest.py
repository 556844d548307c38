"""ROS tests: each module's roscore on a free port of its own; skipped where ROS1 is absent."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from ros_helpers import ROS_MISSING, SKIP_REASON


@pytest.fixture(scope="module")
def roscore(tmp_path_factory: pytest.TempPathFactory) -> Iterator[object]:
    """A roscore on a free port for this module's tests (stopped after them: only its own group)."""
    if ROS_MISSING:
        pytest.skip(SKIP_REASON)
    from twopoint.experiments.ros_procs import Roscore

    with Roscore(Path(tmp_path_factory.mktemp("roscore"))) as core:
        yield core
