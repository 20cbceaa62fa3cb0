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
    try:
        write(tmp)
        fsync(tmp)
    except Exception as exc:  # e.g. a full disk: torch.save's own error names neither the file nor the cause
        tmp.unlink(missing_ok=True)
        free = _free_bytes(path.parent)
        raise OSError(f"could not write {path} ({type(exc).__name__}: {str(exc)[:200]}); "
                      f"{free / 2**20:.1f} MiB free on its file system; the previous {path.name} is unchanged") from exc
    os.replace(tmp, path)
    fsync(path.parent)


def append_line(path: Path, line: str) -> None:
    """Append ``line`` and a newline to ``path``, flushed to disk before this returns; an ``OSError``
    naming the file and the space left on its file system if that fails (a line cut short by it is
    what a stopped process leaves too)."""
    try:
        with open(path, "a") as f:
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())
    except OSError as exc:
        free = _free_bytes(path.parent)
        raise OSError(f"could not append to {path} ({type(exc).__name__}: {str(exc)[:200]}); "
                      f"{free / 2**20:.1f} MiB free on its file system") from exc


def _free_bytes(directory: Path) -> int:
    """Bytes free to this user on the file system of ``directory``."""
    stat = os.statvfs(directory)
    return stat.f_bavail * stat.f_frsize


def replace_text(path: Path, text: str) -> None:
    """:func:`replace_with` for a text."""
    replace_with(path, lambda tmp: tmp.write_text(text))
