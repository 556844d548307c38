"""twopoint.outputs and twopoint.atomic: locks, ownership of run directories, sets of files."""

from __future__ import annotations

import errno
import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest

from twopoint.atomic import atomic_paths, write_text
from twopoint.errors import TwopointError
from twopoint.outputs import OutputLock, check_replaceable, lock_path, staged_dir


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _holder(out: Path) -> subprocess.Popen[str]:
    """Another process holding the lock of ``out`` until its stdin closes."""
    code = (
        "import sys; from twopoint.outputs import OutputLock\n"
        f"with OutputLock({str(out)!r}, 'twopoint autolabel'):\n"
        "    print('held', flush=True); sys.stdin.read()\n"
    )
    p = subprocess.Popen(
        [sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    assert p.stdout is not None and p.stdout.readline().strip() == "held"
    return p


def test_a_second_job_is_refused_while_the_first_holds_the_lock(tmp_path: Path) -> None:
    out = tmp_path / "run"
    p = _holder(out)
    try:
        with pytest.raises(TwopointError) as err, OutputLock(out):
            pass
        msg = str(err.value)
        assert f"out={out}: in use by twopoint autolabel (pid {p.pid} on " in msg
        assert socket.gethostname() in msg
    finally:
        p.communicate("")
    assert not lock_path(out).exists()  # released by its owner
    with OutputLock(out):  # and free again
        assert json.loads(lock_path(out).read_text())["pid"] == os.getpid()
    assert not lock_path(out).exists()


def test_a_stale_lock_of_a_dead_process_is_taken_over_with_a_note(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "run"
    pid = _dead_pid()
    lock_path(out).write_text(json.dumps({"pid": pid, "host": socket.gethostname()}))
    with OutputLock(out):
        assert json.loads(lock_path(out).read_text())["pid"] == os.getpid()
    err = capsys.readouterr().err
    assert f"took over the stale lock of pid {pid}" in err
    assert len(err.strip().splitlines()) == 1


def test_a_lock_of_another_host_is_never_taken_over(tmp_path: Path) -> None:
    out = tmp_path / "run"
    lock_path(out).write_text(json.dumps({"pid": _dead_pid(), "host": "elsewhere.example"}))
    with pytest.raises(TwopointError, match="on elsewhere.example"), OutputLock(out):
        pass
    assert lock_path(out).exists()


def test_a_directory_not_ours_is_never_replaced(tmp_path: Path) -> None:
    home = tmp_path / "home"
    home.mkdir()
    (home / "notes.txt").write_text("mine")
    for force in (False, True):
        with pytest.raises(TwopointError, match="not replacing it"):
            check_replaceable(home, "an autolabel run", lambda p: False, force)
    assert (home / "notes.txt").read_text() == "mine"
    (tmp_path / "empty").mkdir()
    assert not check_replaceable(tmp_path / "empty", "a run", lambda p: False, False)
    with pytest.raises(TwopointError, match="force=true replaces it"):
        check_replaceable(home, "a run", lambda p: True, False)
    assert check_replaceable(home, "a run", lambda p: True, True)


def test_a_set_of_files_appears_together_or_not_at_all(tmp_path: Path) -> None:
    a, b, c = (tmp_path / f"est.{s}" for s in ("tum", "json", "bag"))
    with pytest.raises(OSError) as err, atomic_paths([a, b, c]) as (ta, tb, tc):
        ta.write_text("tum")
        tb.write_text("json")
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # a write that fails on a full disk
    assert err.value.filename == str(tmp_path)  # the error names where it was writing
    assert list(tmp_path.iterdir()) == []
    with atomic_paths([a, b, c]) as (ta, tb, tc):
        for t in (ta, tb, tc):
            t.write_text(t.name)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.bag", "est.json", "est.tum"]


def test_a_write_error_without_a_file_names_the_output(tmp_path: Path) -> None:
    target = tmp_path / "m.json"
    with pytest.raises(OSError) as err, atomic_paths([target]):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert err.value.filename == str(target)
    write_text(target, "x")
    assert target.read_text() == "x"


def test_a_staged_directory_replaces_the_old_one_only_when_complete(tmp_path: Path) -> None:
    out = tmp_path / "run"
    with staged_dir(out) as tmp:
        (tmp / "a.txt").write_text("1")
    with pytest.raises(RuntimeError), staged_dir(out) as tmp:
        (tmp / "a.txt").write_text("2")
        raise RuntimeError("killed half-way")
    assert (out / "a.txt").read_text() == "1"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]
