"""The sweep's processes under signals and crashes: ``lfd sweep`` in a subprocess over the sleeper fixture.

Every process of a sweep started here has its working directory inside the test's temporary folder (the sweep
and its workers run there, each kernel in its run folder), so "nothing left behind" is checked on every process
of the machine, whoever its parent is now: none may have its cwd in that folder.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sweep_helpers import kernels_in, processes_in, wait_for, write_sweep

pytestmark = pytest.mark.usefixtures("lfd_kernel")

#: Runs whose one cell would take ten minutes: a sweep that exits within the tests' minute stopped them.
LONG = "notebooks: [sleeper]\nparameters: {seconds: 600.0}\ngrid: {seed: [0, 1, 2, 3]}\n"


def start_sweep(tmp_path: Path, body: str, jobs: int = 2) -> subprocess.Popen:
    sweep_file = write_sweep(tmp_path / "p.yaml", body)
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lfd",
            "sweep",
            str(sweep_file),
            "--jobs",
            str(jobs),
            "--results",
            str(tmp_path / "results"),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def assert_nothing_left(tmp_path: Path, within: float = 5.0) -> None:
    wait_for(
        lambda: not processes_in(tmp_path),
        within,
        f"no process in {tmp_path}; left: {[(p.pid, p.name()) for p in processes_in(tmp_path)]}",
    )


@pytest.mark.parametrize(
    "signals, status",
    [
        ((signal.SIGINT,), 130),
        ((signal.SIGINT, signal.SIGINT), 130),
        ((signal.SIGTERM,), 143),
    ],
)
def test_signals_stop_the_sweep_and_every_process_it_started(tmp_path, signals, status):
    proc = start_sweep(tmp_path, LONG)
    try:
        kernels_started = wait_for(lambda: len(kernels_in(tmp_path)) == 2 and kernels_in(tmp_path), 60, "two kernels")
        started = [p.pid for p in processes_in(tmp_path)]
        assert len(started) >= 5  # the sweep, two workers, two kernels
        for signum in signals:
            proc.send_signal(signum)
            time.sleep(0.05)
        # The running cells would take ten minutes: exiting at all means the sweep stopped them, not waited.
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == status, err
    assert "Traceback" not in err and "resume" in err
    assert_nothing_left(tmp_path)
    # The interrupted runs have no status: the next sweep redoes them. A stop that had its few seconds removed
    # their folders and says so in sweep.json; one at once (a second SIGINT before the first stop finished) leaves
    # them marked for the next sweep to remove, and sweep.json saying "running" with no sweep holding the lock.
    sweep_dir = tmp_path / "results" / "p"
    assert not any((sweep_dir / f"s{i}" / "run.json").exists() for i in range(4))
    info = json.loads((sweep_dir / "sweep.json").read_text())
    if info["state"] == "interrupted":
        assert info["error"] == f"stopped by {signals[0].name}"
        assert sorted(p.name for p in sweep_dir.iterdir()) == ["sweep.json"]
    else:
        assert len(signals) == 2 and info["state"] == "running"
        for name in kernels_started:  # removed by the first stop before the second one came, or still marked
            assert not (sweep_dir / name).exists() or (sweep_dir / name / ".running").is_file()


def test_sigkill_of_the_sweep_takes_its_workers_and_kernels_along(tmp_path):
    proc = start_sweep(tmp_path, LONG)
    try:
        wait_for(lambda: len(kernels_in(tmp_path)) == 2, 60, "two kernels running")
        proc.kill()
        proc.wait(timeout=5)
        assert_nothing_left(tmp_path, within=6.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    # The workers killed their kernels: a kernel left to notice by itself that its parent had gone logs it. At
    # load 15 on 2 cores one of the two kernels once did (the nothing-left check above still held), so this asks
    # that at least one worker killed its kernel, which the worker's SIGTERM path alone can do.
    logs = [p.read_text() for p in (tmp_path / "results" / "p").glob("s*/kernel.log")]
    assert len(logs) == 2 and not all("Parent appears to have exited" in log for log in logs)


def test_a_dead_kernel_or_worker_fails_only_its_own_run(tmp_path):
    body = "notebooks: [sleeper]\nparameters: {seconds: 3.0}\ngrid: {seed: [0, 1, 2, 3, 4]}\n"
    proc = start_sweep(tmp_path, body)
    sweep_dir = tmp_path / "results" / "p"

    def executing(run):
        # Once papermill has written the output notebook, the kernel is up and executing its cells.
        wait_for(lambda: (sweep_dir / run / "sleeper.ipynb").exists(), 60, f"run {run} executing")
        kernel = kernels_in(tmp_path)[run]
        assert "lfd.sweep.worker" in " ".join(kernel.parent().cmdline())
        return kernel

    try:
        executing("s1").kill()  # SIGKILL of a kernel
        executing("s2").parent().kill()  # SIGKILL of a worker
        executing("s3").parent().terminate()  # SIGTERM of a worker: it kills its kernel itself
        _, err = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
    status = {i: json.loads((sweep_dir / f"s{i}" / "run.json").read_text()) for i in range(5)}
    assert proc.returncode == 3, err  # the exit status counts the failed runs
    assert status[0]["status"] == status[4]["status"] == "complete"
    assert status[1]["status"] == "failed" and status[1]["error"]["notebook"] == "sleeper"
    for i, signame in ((2, "SIGKILL"), (3, "SIGTERM")):
        assert status[i]["status"] == "failed" and status[i]["error"]["ename"] == "WorkerDied"
        assert signame in status[i]["error"]["evalue"]
    # Killed by its worker, not left to notice its parent is gone (ipykernel's poller logs that it did).
    assert "Parent appears to have exited" not in (sweep_dir / "s3" / "kernel.log").read_text()
    assert "Traceback" not in err
    md = (sweep_dir / "summary.md").read_text()
    assert "2 complete and 3 failed runs" in md and "`s2`: None cell None: WorkerDied" in md
    assert_nothing_left(tmp_path)


@pytest.mark.parametrize("exits", [True, False])
def test_a_late_second_sigint_cannot_turn_the_exit_status_into_a_traceback(exits):
    # The CI race: the first SIGINT's stop finished within the 50 ms before the second one arrived, which then
    # met Python's default handler (exit -2 instead of 130). In-process, deterministic: interrupt, leave the
    # handler's scope, signal again.
    from lfd.sweep.runner import Signals, SweepInterrupted

    seconds = []
    saved, previous_term = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    # Python's own handler, even when the suite was started in a shell's background (with SIGINT ignored)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    previous = signal.default_int_handler
    try:
        with pytest.raises(SweepInterrupted), Signals(lambda: seconds.append(1), ignore_after_interrupt=exits):
            signal.raise_signal(signal.SIGINT)
        if exits:
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
            signal.raise_signal(signal.SIGINT)  # ignored: nothing raised
        else:
            assert signal.getsignal(signal.SIGINT) is previous
            with pytest.raises(KeyboardInterrupt):
                signal.raise_signal(signal.SIGINT)
        assert seconds == []
    finally:
        signal.signal(signal.SIGINT, saved)
        signal.signal(signal.SIGTERM, previous_term)


def test_a_sweep_not_interrupted_gets_its_handlers_back():
    from lfd.sweep.runner import Signals

    previous = signal.getsignal(signal.SIGINT)
    with Signals(lambda: None, ignore_after_interrupt=True):
        assert signal.getsignal(signal.SIGINT) is not previous
    assert signal.getsignal(signal.SIGINT) is previous
