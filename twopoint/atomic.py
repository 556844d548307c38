"""Atomic file output: write under a temporary name beside the target, fsync, rename when complete.

A failed write never leaves a half-written file under the real name, and removes its partial file.
A set of files (:func:`atomic_paths`) is written to partials first and renamed only when every one
is complete, with SIGINT/SIGTERM held back during the renames, so the set appears together or not
at all. A write error that names no file (``No space left on device`` from ``write``) is re-raised
naming the output it was writing. Run directories and their locks: ``twopoint.outputs``.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import signal
import threading
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def partial_path(path: Path) -> Path:
    """The temporary name used while ``path`` is being written: ``<dir>/.<name>.partial``."""
    return path.with_name(f".{path.name}.partial")


def ensure_parent(path: Path) -> None:
    """Create the directories above ``path``; an OSError says it could not create them."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = f"cannot create the output directory ({exc.strerror or exc})"
        raise OSError(exc.errno, reason, exc.filename) from exc


def naming(exc: OSError, path: str | os.PathLike[str]) -> OSError:
    """``exc`` with ``path`` as its file when it names none (``ENOSPC`` from a bare ``write``)."""
    if exc.filename is not None or exc.errno is None:
        return exc
    new = OSError(exc.errno, exc.strerror or os.strerror(exc.errno), os.fspath(path))
    new.__cause__ = exc
    return new


def _fsync_enabled() -> bool:
    """False where ``TWOPOINT_FSYNC=0`` (a scratch machine or a test run that trades durability
    against a power cut for speed; renames stay atomic)."""
    return os.environ.get("TWOPOINT_FSYNC", "1") != "0"


def fsync_path(path: str | os.PathLike[str]) -> None:
    """Flush ``path`` (a file or a directory) to the disk."""
    if not _fsync_enabled():
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def fsync_tree(root: Path) -> None:
    """fsync every file and directory under ``root`` (before the rename that publishes it)."""
    for dirpath, _, names in os.walk(root):
        for n in names:
            fsync_path(os.path.join(dirpath, n))
        fsync_path(dirpath)


@contextmanager
def signals_held() -> Iterator[None]:
    """Hold back SIGINT and SIGTERM (delivered on leaving) around a few renames, so an interrupt
    cannot land between them; a no-op outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it is fsynced and replaces ``path``, on error
    it is removed.

    The final rename is inside the ``try``: if it fails (``path`` is a non-empty directory, the
    directory became read-only) the partial file is removed too and the error propagates.
    """
    with atomic_paths([path]) as (tmp,):
        yield tmp


@contextmanager
def atomic_paths(paths: Sequence[str | os.PathLike[str]]) -> Iterator[list[Path]]:
    """Temporary paths for a set of files that appear together or not at all.

    Each is written to ``<dir>/.<name>.partial``; when the body returns, every partial is fsynced
    and renamed to its target (signals held back); on any error, every partial is removed and no
    target is touched.
    """
    targets = [Path(p) for p in paths]
    for t in targets:
        ensure_parent(t)
    tmps = [partial_path(t) for t in targets]
    try:
        try:
            yield tmps
            for tmp in tmps:
                if tmp.is_file():
                    fsync_path(tmp)
        except OSError as exc:
            raise naming(exc, targets[0] if len(targets) == 1 else targets[0].parent) from None
        with signals_held():
            for tmp, target in zip(tmps, targets, strict=True):
                os.replace(tmp, target)
            for parent in {t.parent for t in targets}:
                with contextlib.suppress(OSError):
                    fsync_path(parent)
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(OSError):  # keep the original error if the cleanup fails too
                tmp.unlink(missing_ok=True)
        raise


def write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as indented JSON (numpy scalars as floats) to ``path`` atomically."""
    write_text(path, json.dumps(data, indent=2, default=float) + "\n")


def is_disk_full(exc: BaseException) -> bool:
    """Whether ``exc`` is a full disk (or a file-size limit)."""
    return isinstance(exc, OSError) and exc.errno in (errno.ENOSPC, errno.EDQUOT, errno.EFBIG)
