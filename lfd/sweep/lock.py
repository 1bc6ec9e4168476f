"""One sweep at a time per results folder: an exclusive lock on ``<sweep dir>/.lock``.

The lock is an ``fcntl.flock`` on the file, held for as long as the sweep runs; the kernel releases it when the
holder exits however it exits (even ``kill -9``), so there is no check-then-write race and no lock outlives its
process. The file's content says who holds it (PID, host, start time, command line), for the error message of
the sweep that finds it taken.

A lock file with content whose ``flock`` is free was left by a holder that died without cleaning up: on the same
host that is certain (flock is authoritative there), and the new sweep takes it over and says so. A holder on
another host (a results folder on a network file system) cannot be checked from here: the sweep refuses and
names the file to delete once that sweep is known to be gone.
"""

from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import sys
import time
from pathlib import Path

from lfd.sweep.layout import LOCK_FILE
from lfd.sweep.spec import SweepError

__all__ = ["SweepLocked", "SweepLock", "live_holder"]


class SweepLocked(SweepError):
    """The results folder is locked by another sweep (one line naming the holder)."""


def _describe(holder: dict) -> str:
    return (
        f"PID {holder.get('pid', '?')} on host {holder.get('host', '?')}, started "
        f"{holder.get('started', '?')}: {holder.get('command', '?')}"
    )


def _pid_alive(pid) -> bool:
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True  # someone else's process, or a value we cannot check: assume alive
    return True


def live_holder(sweep_dir: str | os.PathLike) -> dict | None:
    """Who holds the lock of ``sweep_dir``, as far as can be told without taking it: the holder's line when its
    process is alive on this host (or on another host, which cannot be checked), None when there is no lock or
    only a stale one.

    Read-only on purpose: probing with ``flock`` would hold the lock for a moment, and a sweep starting in that
    moment would find its folder locked.
    """
    path = Path(sweep_dir) / LOCK_FILE
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return None
    try:
        holder = json.loads(text)
    except json.JSONDecodeError:
        return None
    if not isinstance(holder, dict):
        return None
    if holder.get("host") == socket.gethostname() and not _pid_alive(holder.get("pid")):
        return None
    return holder


class SweepLock:
    """The lock of one sweep folder; a context manager.

    Parameters
    ----------
    sweep_dir : path
        The results folder (``results/<sweep>``); created if missing.
    command : str, optional
        What to write as the holder's command (default: this process's command line).
    notify : callable, optional
        Called with one line when a stale lock is taken over (default: print to stderr).

    Raises
    ------
    SweepLocked
        On :meth:`acquire`, when another live sweep holds the folder.
    """

    def __init__(self, sweep_dir: str | os.PathLike, command: str | None = None, notify=None):
        self.path = Path(sweep_dir) / LOCK_FILE
        self.command = command if command is not None else " ".join([sys.executable] + sys.argv)
        self.notify = notify or (lambda line: print(line, file=sys.stderr))
        self._fd: int | None = None
        self.taken_over: dict | None = None

    def _read(self, fd: int) -> dict:
        os.lseek(fd, 0, os.SEEK_SET)
        text = os.read(fd, 65536).decode(errors="replace")
        if not text.strip():
            return {}
        try:
            holder = json.loads(text)
        except json.JSONDecodeError:
            return {"command": text.strip()[:200]}
        return holder if isinstance(holder, dict) else {}

    def acquire(self) -> SweepLock:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        host = socket.gethostname()
        while True:
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    os.close(fd)
                    raise
                holder = {}
                for _ in range(20):  # the holder writes its line right after locking: give it a moment
                    holder = self._read(fd)
                    if holder:
                        break
                    time.sleep(0.05)
                os.close(fd)
                raise SweepLocked(
                    f"{self.path.parent}: another sweep is running on this folder "
                    f"({_describe(holder) if holder else 'holder unknown'}); wait for it or stop it"
                ) from None
            # A holder that released the lock may have unlinked the file between our open and our flock: then we
            # hold a lock on a deleted file, and must start again on the path's current file.
            try:
                same = os.stat(self.path).st_ino == os.fstat(fd).st_ino
            except FileNotFoundError:
                same = False
            if same:
                break
            os.close(fd)
        previous = self._read(fd)
        if previous:
            if previous.get("host") not in (None, host):
                fcntl.flock(fd, fcntl.LOCK_UN)
                os.close(fd)
                raise SweepLocked(
                    f"{self.path.parent}: locked by a sweep on another host ({_describe(previous)}); "
                    f"if it is no longer running, delete {self.path}"
                )
            self.taken_over = previous
            state = "gone" if not _pid_alive(previous.get("pid")) else "no longer holding the lock"
            self.notify(
                f"{self.path.parent}: taking over the stale lock of {_describe(previous)} (that process is {state})"
            )
        info = {
            "pid": os.getpid(),
            "host": host,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            "command": self.command,
        }
        os.ftruncate(fd, 0)
        os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
        os.fsync(fd)
        self._fd = fd
        return self

    def release(self) -> None:
        """Delete the lock file and release the lock (in that order: see :meth:`acquire`)."""
        if self._fd is None:
            return
        try:
            os.unlink(self.path)
        except FileNotFoundError:
            pass
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)
        self._fd = None

    def __enter__(self) -> SweepLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()
