"""Jobs on a Dask cluster (``lfd sweep --scheduler tcp://host:8786``), with the interface of the local pool.

The cluster's workers must see the same file system as the sweep (they write into its results folder) and have
``lfd`` and the kernel installed. A worker that dies mid-job is Dask's to handle: the scheduler gives the job to
another worker (a job clears its folder when it starts, so a second attempt starts clean) and, after repeated
deaths (``distributed.scheduler.allowed-failures``), fails it with ``KilledWorker``, which fails that run only.

Dask cannot interrupt a running task, so on SIGINT/SIGTERM the sweep sets a ``distributed.Event`` that every
job watches: a job that sees it kills its kernel, writes no status (the next sweep redoes the run) and ends.
"""

from __future__ import annotations

import time
import uuid
from pathlib import Path

from lfd.optional import require
from lfd.sweep.job import fail_job, run_job

__all__ = ["DaskPool"]


class DaskPool:
    """Up to ``size`` jobs in flight on the cluster at ``scheduler`` (an address or a Cluster object)."""

    def __init__(self, scheduler, size: int):
        Client = require("distributed").Client

        self.client = Client(scheduler, timeout="20s")
        self.size = size
        self.description = f"dask scheduler {self.client.scheduler.address}"
        self.pending: dict = {}
        # Set on stop: each job watches it and kills its kernel (see lfd.sweep.job).
        self.stop_event = f"lfd-stop-{uuid.uuid4().hex}"

    @property
    def busy(self) -> int:
        return len(self.pending)

    def has_room(self) -> bool:
        return self.busy < self.size

    def pids(self) -> list[int]:
        return []

    def submit(self, job: dict) -> None:
        # pure=False: a job has side effects (its folder), it must run even if an identical one ran before.
        future = self.client.submit(
            run_job,
            {**job, "stop_event": self.stop_event},
            pure=False,
            key=f"lfd-{Path(job['final_dir']).name}-{uuid.uuid4().hex}",
        )
        self.pending[future] = job

    def wait(self, timeout: float) -> list[tuple[dict, dict]]:
        deadline = time.monotonic() + timeout
        while True:
            finished = [f for f in self.pending if f.done()]
            if finished or time.monotonic() >= deadline:
                break
            time.sleep(min(0.1, max(0.0, deadline - time.monotonic())))
        done = []
        for future in finished:
            job = self.pending.pop(future)
            try:
                result = future.result()
            except Exception as exc:  # KilledWorker, a job that raised outside the notebooks, a lost scheduler
                error = {
                    "notebook": None,
                    "cell": None,
                    "ename": type(exc).__name__,
                    "evalue": str(exc).strip().splitlines()[-1] if str(exc).strip() else "",
                    "traceback": "",
                }
                result = fail_job(job, error)
            done.append((job, result))
        return done

    def stop(self, grace: float = 3.0) -> None:
        """Cancel every job; running ones see the stop event and kill their kernels."""
        Event = require("distributed").Event

        try:
            Event(self.stop_event, client=self.client).set()
            self.client.cancel(list(self.pending), force=True)
        except Exception:
            pass
        self.close(timeout=grace)

    def kill(self) -> None:
        """Nothing that could block: the jobs' kernels are the cluster's to stop (the sweep exits at once)."""

    def close(self, timeout: float = 5.0) -> None:
        try:
            self.client.close(timeout=timeout)
        except Exception:
            pass
