"""Atomic writes: the target appears only when complete; a failure leaves it untouched."""

import json
from pathlib import Path

import pytest

from twopoint.atomic import atomic_path, write_json


def test_write_json_creates_parents_and_replaces(tmp_path: Path) -> None:
    path = tmp_path / "a" / "m.json"
    write_json(path, {"x": 1})
    write_json(path, {"x": 2})
    assert json.loads(path.read_text()) == {"x": 2}
    assert [p.name for p in path.parent.iterdir()] == ["m.json"]


def test_failure_keeps_the_old_file_and_removes_the_partial(tmp_path: Path) -> None:
    path = tmp_path / "m.txt"
    path.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert path.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["m.txt"]
