"""Provenance of a run, as an experiment tracker records it: code version, environment, time and command.

Each ``run.json`` holds a ``provenance`` mapping::

    git:       {commit: <sha> | "unknown", dirty: true | false | "unknown"}   of the repository holding lfd
    versions:  {numpy: 2.4.6, ...}     installed versions of lfd's pinned dependencies (pyproject's lists)
    python:    3.11.x (implementation)
    platform:  Linux-...-x86_64 (platform.platform()), host, cpu_count (logical CPUs this process may use)
    started, finished: local time, ISO 8601 with the UTC offset
    command:   the command line of the sweep

and ``sweep.json`` the sweep's ``machine`` (the same, without the versions) and ``cpu_seconds``
(:func:`cpu_seconds` at its end).
"""

from __future__ import annotations

import functools
import os
import platform
import re
import resource
import shlex
import socket
import subprocess
import sys
import time
from importlib import metadata
from pathlib import Path

__all__ = ["git_state", "pinned_versions", "environment", "machine", "cpu_seconds", "now", "command_line"]

REPO_ROOT = Path(__file__).resolve().parents[2]
_REQUIREMENT_NAME = re.compile(r"^\s*([A-Za-z0-9][A-Za-z0-9._-]*)")
_EXTRA = re.compile(r"extra\s*==\s*['\"]([^'\"]+)['\"]")


def now() -> str:
    """The local time, ISO 8601 with the UTC offset (``2026-01-31T12:00:00+0100``)."""
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def command_line() -> str:
    """This process's command line, ``python -m lfd ...`` when it runs lfd's CLI as a module."""

    argv = list(sys.argv) or [""]
    try:
        as_module = Path(argv[0]).resolve() == Path(__file__).resolve().parents[1] / "__main__.py"
    except OSError:
        as_module = False
    head = ["python", "-m", "lfd"] if as_module else [argv[0] or sys.executable]
    return shlex.join(head + argv[1:])


def git_state(repo: str | os.PathLike = REPO_ROOT) -> dict:
    """``{"commit": sha, "dirty": bool}`` of the git work tree at ``repo``; ``"unknown"`` for what cannot be
    read (no git, not a repository, a timeout).

    Dirty means a tracked file differs from the commit (``git status --porcelain --untracked-files=no``):
    untracked files (scratch notebooks, results) do not make a run irreproducible from the commit.
    """

    def git(*args) -> str | None:
        try:
            out = subprocess.run(["git", "-C", str(repo), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return None
        return out.stdout if out.returncode == 0 else None

    commit = git("rev-parse", "HEAD")
    status = git("status", "--porcelain", "--untracked-files=no") if commit is not None else None
    return {
        "commit": commit.strip() if commit else "unknown",
        "dirty": "unknown" if status is None else bool(status.strip()),
    }


@functools.lru_cache(maxsize=1)
def pinned_versions() -> dict:
    """Installed versions of the distributions lfd's metadata pins: the core ones (``"not installed"`` when
    missing) and those of the extras that are installed, but not the ``test`` extra's tools."""

    try:
        requirements = metadata.requires("lfd") or []
    except metadata.PackageNotFoundError:
        return {}
    out = {}
    for req in requirements:
        spec, _, marker = req.partition(";")
        m = _REQUIREMENT_NAME.match(spec)
        extra = _EXTRA.search(marker)
        if not m or m.group(1).lower() == "lfd" or (extra and extra.group(1) == "test"):
            continue
        try:
            out[m.group(1)] = metadata.version(m.group(1))
        except metadata.PackageNotFoundError:
            if not extra:
                out[m.group(1)] = "not installed"
    return dict(sorted(out.items(), key=lambda kv: kv[0].lower()))


def machine() -> dict:
    """The machine this process runs on: Python, platform, host and the number of CPUs it may use."""
    cpus: int | None
    try:
        cpus = len(os.sched_getaffinity(0))  # what a container or taskset leaves us, not the host's count
    except (AttributeError, OSError):
        cpus = os.cpu_count()
    return {
        "python": f"{platform.python_version()} ({sys.implementation.name})",
        "platform": platform.platform(),
        "host": socket.gethostname(),
        "cpu_count": cpus,
    }


def environment() -> dict:
    """Where a run executes: :func:`machine` and the pinned dependencies' versions."""
    return {**machine(), "versions": pinned_versions()}


def cpu_seconds() -> float:
    """User + system CPU time [s] of this process and of its children that have ended and been waited for.

    Called by the sweep at its end, after its local workers (and, through them, their kernels) are reaped, it is
    the CPU the sweep cost on this machine; the workers of a Dask cluster elsewhere are not in it.
    """
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime
