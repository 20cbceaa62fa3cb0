"""Writing a run's files so that a stopped process, or a machine that went down, leaves each whole."""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path


def fsync(path: Path) -> None:
    """Flush a file's (or a directory's entries') writes to disk."""
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def replace_with(path: Path, write: Callable[[Path], object]) -> None:
    """Write ``path`` anew with ``write(tmp)``: into a temporary file beside it, flushed to disk,
    then renamed over it, the directory entry flushed too; meanwhile ``path`` stays the old file."""
    tmp = path.with_name(path.name + ".tmp")
    write(tmp)
    fsync(tmp)
    os.replace(tmp, path)
    fsync(path.parent)


def replace_text(path: Path, text: str) -> None:
    """:func:`replace_with` for a text."""
    replace_with(path, lambda tmp: tmp.write_text(text))
