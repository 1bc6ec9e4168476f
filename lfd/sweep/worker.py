"""Local worker processes: the pool (:class:`LocalPool`) and the worker side (``python -m lfd.sweep.worker``).

Each worker is a plain subprocess in a session of its own (a Ctrl-C on the terminal reaches only the sweep, which
then stops the workers itself). The parent writes one job per line, as JSON, on the worker's stdin; the worker
answers on its stdout, one JSON line per event: ``{"kernel": pid}`` when it starts a kernel (``null`` when the
kernel is gone) and ``{"result": {...}}`` when the job ends. Anything else the worker prints goes to stderr.

No process outlives the sweep:

- a worker gets SIGTERM when the sweep dies, however it dies (``prctl(PR_SET_PDEATHSIG)`` on Linux), and checks
  twice a second that its parent is still the one that started it (the fallback elsewhere, and the guard against
  a parent that died before ``prctl``);
- on SIGTERM (or SIGHUP, or its parent gone) a worker SIGKILLs its kernel's process group and exits at once;
- a kernel exits within a second when its worker dies (ipykernel's parent poller), and the pool also kills it
  when it sees the worker die;
- a worker that dies fails only the job it was running (``WorkerDied``; its partial outputs are kept) and is
  replaced for the next job;
- a job that fails outside its notebooks (its folder cannot be written) fails alone (:func:`lfd.sweep.job.run_job`).
"""

from __future__ import annotations

import ctypes
import json
import os
import selectors
import signal
import subprocess
import sys
import threading
import time

from lfd.sweep.job import fail_job, kill_group, run_job

__all__ = ["LocalPool", "main"]

_PR_SET_PDEATHSIG = 1


def _signal_name(returncode: int) -> str:
    """How a worker ended: killed by a signal (negative code), or stopped by one through its handler, which
    exits with 128 + the signal's number."""

    def name(signum: int) -> str:
        try:
            return signal.Signals(signum).name
        except ValueError:
            return f"signal {signum}"

    if returncode is not None and returncode < 0:
        return f"killed by {name(-returncode)}"
    if returncode is not None and 128 < returncode <= 128 + 64:
        return f"stopped by {name(returncode - 128)} (exit status {returncode})"
    return f"exited with status {returncode}"


class _Worker:
    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.job: dict | None = None
        self.kernel: int | None = None
        self.buffer = b""


class LocalPool:
    """Up to ``size`` worker processes on this machine, started as jobs need them."""

    description = "local processes"

    def __init__(self, size: int):
        self.size = size
        self.workers: list[_Worker] = []
        self.selector = selectors.DefaultSelector()

    # ---------------------------------------------------------------- parent side
    def _spawn(self) -> _Worker:
        proc = subprocess.Popen(
            [sys.executable, "-m", "lfd.sweep.worker", str(os.getpid())],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            start_new_session=True,
            bufsize=0,
        )
        worker = _Worker(proc)
        os.set_blocking(proc.stdout.fileno(), False)
        self.selector.register(proc.stdout, selectors.EVENT_READ, worker)
        self.workers.append(worker)
        return worker

    @property
    def busy(self) -> int:
        return sum(w.job is not None for w in self.workers)

    def has_room(self) -> bool:
        return self.busy < self.size

    def pids(self) -> list[int]:
        return [w.proc.pid for w in self.workers] + [w.kernel for w in self.workers if w.kernel]

    def submit(self, job: dict) -> None:
        line = (json.dumps(job) + "\n").encode()
        while True:
            worker = next((w for w in self.workers if w.job is None), None) or self._spawn()
            try:
                worker.proc.stdin.write(line)
                worker.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                self._forget(worker)  # died while idle: nothing of ours was running there
                continue
            worker.job = job
            return

    def _forget(self, worker: _Worker) -> None:
        try:
            self.selector.unregister(worker.proc.stdout)
        except (KeyError, ValueError):
            pass
        kill_group(worker.kernel)
        for stream in (worker.proc.stdin, worker.proc.stdout):
            try:
                stream.close()
            except OSError:
                pass
        if worker.proc.poll() is None:
            worker.proc.kill()
        worker.proc.wait()
        if worker in self.workers:
            self.workers.remove(worker)

    def wait(self, timeout: float) -> list[tuple[dict, dict]]:
        """Jobs that ended within ``timeout`` seconds, with their results (a dead worker's job as failed)."""

        done = []
        for key, _ in self.selector.select(timeout):
            worker: _Worker = key.data
            try:
                data = os.read(worker.proc.stdout.fileno(), 1 << 16)
            except BlockingIOError:
                continue
            if not data:  # the worker is gone
                job, kernel = worker.job, worker.kernel
                self._forget(worker)
                if job is not None:
                    error = {
                        "notebook": None,
                        "cell": None,
                        "ename": "WorkerDied",
                        "evalue": f"worker process {worker.proc.pid} {_signal_name(worker.proc.returncode)}"
                        f" while running this job" + (f" (its kernel {kernel} was killed too)" if kernel else ""),
                        "traceback": "",
                    }
                    done.append((job, fail_job(job, error)))
                continue
            worker.buffer += data
            *lines, worker.buffer = worker.buffer.split(b"\n")
            for line in lines:
                message = json.loads(line)
                if "kernel" in message:
                    worker.kernel = message["kernel"]
                elif "result" in message and worker.job is not None:
                    done.append((worker.job, message["result"]))
                    worker.job = None
        return done

    def stop(self, grace: float = 3.0) -> None:
        """SIGTERM every worker (each kills its kernel and exits), then SIGKILL whatever is left after ``grace``."""
        for w in self.workers:
            if w.proc.poll() is None:
                try:
                    w.proc.terminate()
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + grace
        while time.monotonic() < deadline and any(w.proc.poll() is None for w in self.workers):
            time.sleep(0.02)
        self.kill()

    def kill(self) -> None:
        """SIGKILL every worker and kernel now (safe from a signal handler: no waiting, no locks)."""
        for w in self.workers:
            kill_group(w.kernel)
            try:
                os.kill(w.proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass

    def close(self) -> None:
        """Let idle workers exit (stdin closed) and reap them."""
        for w in list(self.workers):
            try:
                w.proc.stdin.close()
            except OSError:
                pass
        deadline = time.monotonic() + 5.0
        for w in list(self.workers):
            try:
                w.proc.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
            self._forget(w)
        self.selector.close()


# -------------------------------------------------------------------- worker side
def _die_with_parent(parent: int) -> None:
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def main(argv: list[str] | None = None) -> None:
    parent = int((argv if argv is not None else sys.argv[1:])[0])
    _die_with_parent(parent)
    protocol = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # stray prints of libraries must not garble the protocol
    kernel: list[int | None] = [None]

    def die(code: int) -> None:
        kill_group(kernel[0])
        os._exit(code)

    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, lambda s, frame: die(128 + s))
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides what an interrupt stops

    def watch_parent() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                die(128 + signal.SIGTERM)

    threading.Thread(target=watch_parent, name="lfd-parent-watch", daemon=True).start()

    def on_kernel(pid: int | None) -> None:
        kernel[0] = pid
        protocol.write(json.dumps({"kernel": pid}) + "\n")

    for line in sys.stdin:
        # The job runs in a thread of its own: nbclient replaces the SIGINT and SIGTERM handlers of the main
        # thread while it executes (and leaves the defaults behind), which would let a SIGTERM end this worker
        # without killing its kernel. The main thread only waits, with its handlers in place.
        outcome: list[dict] = []
        thread = threading.Thread(target=_run_job, args=(json.loads(line), on_kernel, outcome), name="lfd-job")
        thread.start()
        while thread.is_alive():
            thread.join(0.2)
        protocol.write(json.dumps({"result": outcome[0]}, default=str) + "\n")


def _run_job(job: dict, on_kernel, outcome: list) -> None:
    outcome.append(run_job(job, on_kernel=on_kernel))


if __name__ == "__main__":
    main()
