"""One place that owns outputs: the lock of an ``out=`` and the replacement of run directories.

* :class:`OutputLock` — ``<parent>/.<name>.lock``, created with ``O_EXCL`` and holding the owner's
  pid, host and command, keeps a second job out of the same ``out=`` (one line, exit 2). A lock
  left by a dead process on this host is taken over, with a note on stderr saying so.
* :func:`check_replaceable` — an existing directory is replaced only when it is one of ours (its
  manifest says so) and only with ``force=true``; a directory that is not ours is never touched.
* :func:`staged_dir` — a run directory is built as ``<parent>/.<name>.partial``, fsynced, and
  swapped in whole (the old one removed only once the new one is in place).
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from twopoint.atomic import (
    ensure_parent,
    fsync_path,
    fsync_tree,
    naming,
    partial_path,
    signals_held,
)
from twopoint.errors import TwopointError

# a lock file still empty after this long was left by a process killed while creating it
_EMPTY_LOCK_STALE_S = 10.0
_held: dict[Path, int] = {}  # locks this process holds -> nesting depth


def prog() -> str:
    """The command's name for messages: ``twopoint <command>`` (as ``twopoint.cli`` sets argv[0])."""
    name = os.path.basename(sys.argv[0]) if sys.argv else ""
    return (
        sys.argv[0]
        if sys.argv and sys.argv[0].startswith("twopoint ")
        else f"twopoint {name}".strip()
    )


def note(text: str) -> None:
    """``twopoint <command>: note: <text>`` on stderr."""
    print(f"{prog()}: note: {text}", file=sys.stderr, flush=True)


def lock_path(out: str | os.PathLike[str]) -> Path:
    """The lock file of output ``out``: ``<parent>/.<name>.lock`` (beside it, never inside)."""
    p = Path(os.path.abspath(out))
    return p.with_name(f".{p.name}.lock")


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


class OutputLock:
    """An exclusive lock on ``out`` for this process (re-entrant within it)."""

    def __init__(self, out: str | os.PathLike[str], command: str | None = None) -> None:
        self.out = Path(out)
        self.path = lock_path(out)
        self.command = command or prog()
        self._made: list[Path] = []  # directories made for the lock: removed with it if empty

    def __enter__(self) -> OutputLock:
        self.acquire()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def acquire(self) -> None:
        """Take the lock; TwopointError in one line when another live job holds it."""
        if self.path in _held:
            _held[self.path] += 1
            return
        self._made = [d for d in self.path.parents if not d.exists()]
        ensure_parent(self.path)
        me = {
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "command": self.command,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        for _ in range(3):
            try:
                fd = os.open(self.path, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            except FileExistsError:
                self._take_over_if_stale()
                continue
            except OSError as exc:
                raise naming(exc, self.path) from None
            try:
                os.write(fd, (json.dumps(me) + "\n").encode())
                os.fsync(fd)
            finally:
                os.close(fd)
            _held[self.path] = 1
            return
        raise TwopointError(f"out={self.out}: cannot take the lock {self.path}")

    def _take_over_if_stale(self) -> None:
        """Remove the lock if its owner is dead (this host); else refuse in one line."""
        try:
            text = self.path.read_text()
            age_s = time.time() - self.path.stat().st_mtime
        except FileNotFoundError:
            return  # released meanwhile: try again
        try:
            owner = json.loads(text)
            pid, host = int(owner["pid"]), str(owner["host"])
        except (ValueError, KeyError, TypeError):
            if age_s < _EMPTY_LOCK_STALE_S:
                raise TwopointError(
                    f"out={self.out}: another job is starting on it (lock {self.path})"
                ) from None
            note(f"took over the unreadable lock {self.path} ({age_s:.0f} s old)")
            self.path.unlink(missing_ok=True)
            return
        if host == socket.gethostname() and not _pid_alive(pid):
            note(
                f"took over the stale lock of pid {pid} on {host}, which is no longer running ({self.path})"
            )
            self.path.unlink(missing_ok=True)
            return
        raise TwopointError(
            f"out={self.out}: in use by {owner.get('command', 'another job')} (pid {pid} on {host}, "
            f"since {owner.get('started', '?')}); wait for it or choose another out= "
            f"(a job that died on another host leaves {self.path}: remove it)"
        )

    def release(self) -> None:
        """Drop the lock (the file, if it is still ours)."""
        depth = _held.get(self.path, 0)
        if depth > 1:
            _held[self.path] = depth - 1
            return
        _held.pop(self.path, None)
        with contextlib.suppress(OSError, ValueError, KeyError, TypeError):
            if int(json.loads(self.path.read_text())["pid"]) == os.getpid():
                self.path.unlink()
        for d in self._made:  # innermost first; a directory the job filled stays
            try:
                d.rmdir()
            except OSError:
                break


def is_empty_dir(path: Path) -> bool:
    """Whether ``path`` is a directory with nothing in it."""
    return path.is_dir() and not path.is_symlink() and not any(path.iterdir())


def check_replaceable(
    out: Path, what: str, is_ours: Callable[[Path], bool], force: bool, exists_hint: str = ""
) -> bool:
    """Whether ``out`` is to be replaced (False: it does not exist or is an empty directory).

    Refuses, in one line: a file or link under the name (always), a directory that is not one of
    ours (always: its files are the user's), one of ours without ``force``.
    """
    if not (out.exists() or out.is_symlink()):
        return False
    if out.is_symlink() or not out.is_dir():
        raise TwopointError(f"{out}: exists and is not {what} directory; not replacing it")
    if is_empty_dir(out):
        return False
    if not is_ours(out):
        raise TwopointError(
            f"{out}: a directory that is not {what} (its manifest does not say so); "
            "not replacing it, with or without force=true: choose another out="
        )
    if not force:
        raise TwopointError(f"{out}: exists{exists_hint}; force=true replaces it")
    return True


def check_parent_writable(out: Path) -> None:
    """TwopointError unless the nearest existing directory above ``out`` is a directory this
    process can create files in (probed with a temporary file: permissions, read-only or
    immutable file systems, a file where a directory should be)."""
    for parent in out.parents:
        if not (parent.exists() or parent.is_symlink()):
            continue
        if not parent.is_dir():
            raise TwopointError(f"out={out}: {parent} is a file, not a directory")
        try:
            fd, probe = tempfile.mkstemp(dir=parent, prefix=".twopoint-probe-")
        except OSError as exc:
            raise TwopointError(
                f"out={out}: cannot write in {parent} ({exc.strerror or exc})"
            ) from None
        os.close(fd)
        os.unlink(probe)
        return


def replace_dir(tmp: Path, out: Path) -> None:
    """Move the finished ``tmp`` to ``out``; an old ``out`` is removed only once it is replaced."""
    old = out.with_name(f".{out.name}.old")
    if old.exists():
        shutil.rmtree(old)
    with signals_held():
        if out.exists():
            os.replace(out, old)
        try:
            os.replace(tmp, out)
        except BaseException:
            if old.exists() and not out.exists():
                os.replace(old, out)
            raise
        with contextlib.suppress(OSError):
            fsync_path(out.parent)
    shutil.rmtree(old, ignore_errors=True)


@contextmanager
def staged_dir(out: Path, fsync: bool = True) -> Iterator[Path]:
    """Yield ``<parent>/.<name>.partial`` (fresh) to build a run directory in; when the body
    returns it is fsynced and swapped in as ``out``; on any error it is removed. Hold the
    :class:`OutputLock` of ``out``: a partial found here is then a dead job's."""
    ensure_parent(out)
    tmp = partial_path(out)
    if tmp.exists():
        shutil.rmtree(tmp)
    try:
        tmp.mkdir()
        try:
            yield tmp
            if fsync:
                fsync_tree(tmp)
        except OSError as exc:
            raise naming(exc, out) from None
        replace_dir(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


MARKER = ".twopoint.json"


def marked_as(out: Path, command: str) -> bool:
    """Whether ``out`` holds the marker a ``command`` run writes into its directory."""
    try:
        return json.loads((out / MARKER).read_text()).get("command") == command
    except (OSError, ValueError, AttributeError):
        return False


def secondary_rank() -> bool:
    """Whether this process is a rank other than 0 of a distributed job: one that Lightning's
    launcher spawned (it sets ``LOCAL_RANK`` in the ranks it starts) or a task of ``srun``
    (``SLURM_PROCID``). Such a rank re-runs the command line of rank 0, which owns the outputs."""
    return any(os.environ.get(k, "0") not in ("", "0") for k in ("LOCAL_RANK", "SLURM_PROCID"))


@contextmanager
def run_dir(
    out: Path,
    command: str,
    keep: Callable[[Path], bool],
    prepare: Callable[[Path], None] | None = None,
) -> Iterator[None]:
    """Own the run directory ``out`` that Hydra writes into (train, eval) for one job.

    Holds the :class:`OutputLock` of ``out``; marks a new directory with ``.twopoint.json``
    (``{"command": ...}``) so a later run knows it is ours; if the job fails and ``out`` did not
    exist before, it is removed unless ``keep(out)`` (e.g. a resumable checkpoint is in it).
    ``prepare(out)``, called under the lock first, refuses or clears what is there.
    """
    if secondary_rank():  # the primary rank holds the lock and owns the directory
        yield
        return
    check_parent_writable(out)
    if out.exists() and not out.is_dir():
        raise TwopointError(f"out={out}: exists and is not a directory")
    with OutputLock(out):
        if prepare is not None:
            prepare(out)
        existed = out.exists() and not is_empty_dir(out)
        try:
            out.mkdir(parents=True, exist_ok=True)
            if not (out / MARKER).exists():
                from twopoint.atomic import write_json

                write_json(
                    out / MARKER,
                    {"command": command, "created": time.strftime("%Y-%m-%dT%H:%M:%S%z")},
                )
        except OSError as exc:
            raise naming(exc, out) from None
        ok = False
        try:
            yield
            ok = True
        except SystemExit as exc:
            ok = exc.code in (0, None)
            raise
        finally:
            if not ok and not existed and not keep(out):
                shutil.rmtree(out, ignore_errors=True)
