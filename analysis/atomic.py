"""Atomic file output: write a temporary in the target's folder, fsync it, ``os.replace`` it.

A reader (or a later run) sees either the previous complete file or the new complete file, never a
truncated one, also when the writer is interrupted (Ctrl-C, a full disk, an exception in a figure
backend); the temporary is removed on failure.

Files get the usual mode under the user's umask (``0o666 & ~umask``, 0644 with the common umask
022), as ``open(path, "w")`` would give: :func:`tempfile.mkstemp` alone makes them 0600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import BinaryIO

__all__ = ["atomic_write", "current_umask", "write_bytes", "write_text"]


def current_umask() -> int:
    """The process's umask (read by setting it and putting it back at once)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | Path, write: Callable[[BinaryIO], object]) -> Path:
    """Call ``write(fh)`` on a binary temporary beside ``path``, then move it onto ``path``.

    The temporary is named ``.<name>.<random>.tmp`` (hidden, never mistaken for an output).
    """
    path = Path(path)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            os.fchmod(fh.fileno(), 0o666 & ~current_umask())
            write(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda fh: fh.write(data))


def write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))
