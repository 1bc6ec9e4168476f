"""The processes of a ROS graph lfd starts: a master and nodes, in one process group, stopped together.

:class:`ProcessGroup` starts each process in one process group of its own (not the terminal's: Ctrl-C reaches the
parent only, which then stops them in order), with its output in a log file, and under ``PR_SET_PDEATHSIG`` on
Linux: a process whose parent dies, even by SIGKILL, gets SIGTERM from the kernel, so nothing outlives the command
that started it. :meth:`ProcessGroup.check` turns a process that exited into one line naming it and the last line
it wrote; :meth:`ProcessGroup.stop` sends SIGTERM to the group, waits, and SIGKILLs what is left.
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import lfd
from lfd.optional import ROS_APT
from lfd.ros.graph import RosError, master_online

__all__ = ["Child", "ProcessGroup", "node_command", "lfd_root"]

# Run by the child before it becomes the command: ask the kernel for SIGTERM when the parent dies (kept across
# exec), then make sure the parent did not die before that.
_SHIM = (
    "import os, signal, sys\n"
    "try:\n"
    "    import ctypes\n"
    "    ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGTERM)\n"
    "except (OSError, AttributeError):\n"
    "    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n"
    "    sys.exit(1)\n"
    "os.execvp(sys.argv[2], sys.argv[2:])\n"
)


def lfd_root() -> Path:
    """The folder holding the ``lfd`` package this process runs (put first on a child's PYTHONPATH)."""
    return Path(lfd.__file__).resolve().parents[1]


def node_command(*args: str) -> list[str]:
    """The command line of an lfd node: ``python -m lfd ros <args>`` with this process's Python."""
    return [sys.executable, "-m", "lfd", "ros", *args]


@dataclass
class Child:
    """A process of the group: its name, command, log file and :class:`subprocess.Popen`."""

    name: str
    argv: list[str]
    log: Path
    popen: subprocess.Popen
    #: Whether the process should run until stopped (its exit, even with code 0, is a failure of the group).
    lasting: bool = True

    @property
    def pid(self) -> int:
        return self.popen.pid

    def last_line(self) -> str:
        """The last non-empty line the process wrote (stdout and stderr), or ''."""
        try:
            lines = [line.strip() for line in self.log.read_text(errors="replace").splitlines() if line.strip()]
        except OSError:
            return ""
        return lines[-1] if lines else ""


class ProcessGroup:
    """Processes started together, in one process group, stopped together (a context manager).

    Parameters
    ----------
    log_dir : path
        Where each process's output goes (``<name>.log``).
    env : dict, optional
        Variables added to this process's environment for every child.
    """

    def __init__(self, log_dir: str | os.PathLike, env: dict | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = dict(env or {})
        self.children: list[Child] = []
        self.pgid: int | None = None

    def _alive(self) -> list[Child]:
        return [c for c in self.children if c.popen.poll() is None]

    def start(self, name: str, argv: list[str], env: dict | None = None, *, lasting: bool = True) -> Child:
        """Start ``argv`` as the process ``name`` (its output in ``<log_dir>/<name>.log``); ``lasting``: it should
        run until stopped (else it may end, with code 0)."""
        exe = shutil.which(argv[0])
        if exe is None:
            raise RosError(f"{argv[0]} is not installed: {ROS_APT}")
        full = {**os.environ, **self.env, **dict(env or {})}
        full["PYTHONPATH"] = os.pathsep.join(p for p in (str(lfd_root()), full.get("PYTHONPATH", "")) if p)
        full.setdefault("PYTHONUNBUFFERED", "1")
        log = self.log_dir / f"{name}.log"
        # a group whose processes all exited is gone; the next process starts a new one
        group = self.pgid if self._alive() else 0
        with open(log, "ab") as out:
            popen = subprocess.Popen(
                [sys.executable, "-c", _SHIM, str(os.getpid()), exe, *argv[1:]],
                stdin=subprocess.DEVNULL,
                stdout=out,
                stderr=subprocess.STDOUT,
                env=full,
                process_group=group,
            )
        if group == 0:
            self.pgid = popen.pid
        child = Child(name, list(argv), log, popen, lasting)
        self.children.append(child)
        return child

    def check(self) -> None:
        """A :class:`RosError` naming the first process that exited (a process not ``lasting``: that failed),
        with its exit code and last line."""
        for child in self.children:
            code = child.popen.poll()
            if code is not None and (child.lasting or code != 0):
                how = f"was killed by signal {-code}" if code < 0 else f"exited with code {code}"
                last = child.last_line()
                raise RosError(f"{child.name} {how}" + (f": {last}" if last else f" (log: {child.log})"))

    def stop_child(self, child: Child, sig: int = signal.SIGTERM, timeout: float = 5.0) -> int:
        """Stop one process (``sig``, then SIGKILL after ``timeout`` s); its exit code."""
        if child.popen.poll() is None:
            try:
                child.popen.send_signal(sig)
                return child.popen.wait(timeout)
            except subprocess.TimeoutExpired:
                child.popen.kill()
        return child.popen.wait()

    def stop(self, timeout: float = 5.0) -> None:
        """SIGTERM to the group, up to ``timeout`` s for every process to exit, SIGKILL to the rest; reaps them."""
        if self._alive() and self.pgid is not None:
            try:
                os.killpg(self.pgid, signal.SIGTERM)
            except ProcessLookupError:
                pass
        deadline = time.monotonic() + timeout
        for child in self.children:
            try:
                child.popen.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        if self._alive() and self.pgid is not None:
            try:
                os.killpg(self.pgid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for child in self.children:
            if child.popen.poll() is None:
                child.popen.kill()
            child.popen.wait()

    def pids(self) -> list[int]:
        return [c.pid for c in self.children]

    def __enter__(self) -> ProcessGroup:
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


def start_master(group: ProcessGroup, port: int, *, timeout: float = 15.0) -> str:
    """Start ``rosmaster`` on 127.0.0.1:``port`` in ``group``; its URI once it answers.

    Raises
    ------
    RosError
        rosmaster not installed, or it exited or did not answer within ``timeout`` seconds (the line says why).
    """
    uri = f"http://127.0.0.1:{int(port)}"
    child = group.start(
        "rosmaster", ["rosmaster", "--core", "-p", str(int(port)), "-w", "3"], env={"ROS_IP": "127.0.0.1"}
    )
    deadline = time.monotonic() + timeout
    while not master_online(uri, timeout=0.5):
        if child.popen.poll() is not None:
            last = child.last_line()
            raise RosError(f"rosmaster on port {port} exited with code {child.popen.returncode}: {last}")
        if time.monotonic() > deadline:
            raise RosError(f"rosmaster on port {port} did not answer within {timeout:g} s (log: {child.log})")
        time.sleep(0.05)
    return uri
