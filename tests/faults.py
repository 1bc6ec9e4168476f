"""A full disk on demand: every write through lfd.io's atomic writers fails from the n-th one on."""

from __future__ import annotations

import errno
from pathlib import Path

import pytest

from lfd import io as lfd_io


class DiskFull:
    """Patches ``lfd.io._write_all`` (every atomic writer ends there): counts the writes and, from write number
    ``fail_from`` on (1-based; None: never), raises ``OSError(ENOSPC)`` as a full disk would.

    Use as ``with DiskFull(n) as disk: ...``; ``disk.count`` is the number of writes tried.
    """

    def __init__(self, fail_from: int | None = None):
        self.monkeypatch = pytest.MonkeyPatch()
        self.fail_from = fail_from
        self.count = 0

    def __enter__(self) -> DiskFull:
        real = lfd_io._write_all

        def write_all(fd: int, data: bytes) -> None:
            self.count += 1
            if self.fail_from is not None and self.count >= self.fail_from:
                raise OSError(errno.ENOSPC, "No space left on device")
            real(fd, data)

        self.monkeypatch.setattr(lfd_io, "_write_all", write_all)
        return self

    def __exit__(self, *exc) -> None:
        self.monkeypatch.undo()


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> content), hidden ones included."""
    folder = Path(folder)
    if not folder.exists():
        return {}
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def folders(folder: Path) -> list[str]:
    """Every folder under ``folder``, relative."""
    return sorted(str(p.relative_to(folder)) for p in Path(folder).rglob("*") if p.is_dir())
