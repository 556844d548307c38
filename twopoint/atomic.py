"""Atomic file output: write under a temporary name beside the target, rename when complete.

A failed write never leaves a half-written file under the real name, and removes its partial file.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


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


@contextmanager
def atomic_path(path: str | os.PathLike[str]) -> Iterator[Path]:
    """Yield a temporary path to write; on success it replaces ``path``, on error it is removed.

    The final rename is inside the ``try``: if it fails (``path`` is a non-empty directory, the
    directory became read-only) the partial file is removed too and the error propagates.
    """
    target = Path(path)
    ensure_parent(target)
    tmp = partial_path(target)
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException:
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
