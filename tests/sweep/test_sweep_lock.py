"""One sweep per results folder (lfd.sweep.lock), in this process and across processes."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest
from sweep_helpers import write_sweep

from lfd.sweep.lock import SweepLock, SweepLocked


def test_a_second_holder_is_refused_with_the_first_ones_identity(tmp_path):
    first = SweepLock(tmp_path, command="lfd sweep first.yaml").acquire()
    holder = json.loads((tmp_path / ".lock").read_text())
    assert (holder["pid"], holder["host"], holder["command"]) == (
        os.getpid(),
        socket.gethostname(),
        "lfd sweep first.yaml",
    )
    with pytest.raises(SweepLocked) as info:
        SweepLock(tmp_path, command="lfd sweep second.yaml").acquire()
    message = str(info.value)
    assert "\n" not in message and f"PID {os.getpid()} on host {socket.gethostname()}" in message
    assert "lfd sweep first.yaml" in message and holder["started"] in message
    first.release()
    assert not (tmp_path / ".lock").exists()
    with SweepLock(tmp_path, command="third"):
        assert json.loads((tmp_path / ".lock").read_text())["command"] == "third"


def test_a_dead_holders_lock_is_taken_over_and_says_so(tmp_path):
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / ".lock").write_text(
        json.dumps(
            {
                "pid": dead.pid,
                "host": socket.gethostname(),
                "started": "2020-01-01T00:00:00",
                "command": "lfd sweep old",
            }
        )
    )
    said = []
    lock = SweepLock(tmp_path, command="new", notify=said.append).acquire()
    try:
        assert len(said) == 1 and f"stale lock of PID {dead.pid}" in said[0] and "lfd sweep old" in said[0]
        assert "gone" in said[0]
        assert json.loads((tmp_path / ".lock").read_text())["pid"] == os.getpid()
    finally:
        lock.release()


def test_a_lock_from_another_host_is_not_guessed_at(tmp_path):
    (tmp_path / ".lock").write_text(json.dumps({"pid": 1, "host": "elsewhere", "started": "x", "command": "c"}))
    with pytest.raises(SweepLocked, match=r"another host .*PID 1 on host elsewhere.*delete .*\.lock"):
        SweepLock(tmp_path).acquire()


def test_racing_processes_get_exactly_one_lock(tmp_path):
    # Each process imports, says it is ready, and waits for "go"; then all try at once, and the winner holds on
    # until every other one has tried.
    code = (
        "import os, sys, time\nfrom lfd.sweep.lock import SweepLock, SweepLocked\n"
        "d = sys.argv[1]\nopen(os.path.join(d, 'ready-' + sys.argv[2]), 'w').close()\n"
        "while not os.path.exists(os.path.join(d, 'go')):\n    time.sleep(0.001)\n"
        "try:\n    SweepLock(os.path.join(d, 'sweep')).acquire()\nexcept SweepLocked:\n"
        "    open(os.path.join(d, 'tried-' + sys.argv[2]), 'w').close()\n    sys.exit(3)\n"
        "t_end = time.time() + 20\n"
        "while len([f for f in os.listdir(d) if f.startswith('tried-')]) < 3 and time.time() < t_end:\n"
        "    time.sleep(0.01)\n"
    )
    procs = [subprocess.Popen([sys.executable, "-c", code, str(tmp_path), str(i)]) for i in range(4)]
    deadline = time.monotonic() + 60
    while len(list(tmp_path.glob("ready-*"))) < 4 and time.monotonic() < deadline:
        time.sleep(0.01)
    (tmp_path / "go").touch()
    codes = sorted(p.wait(timeout=60) for p in procs)
    assert codes == [0, 3, 3, 3]


@pytest.mark.usefixtures("lfd_kernel")
def test_lfd_sweep_on_a_locked_folder_exits_at_once_and_touches_nothing(tmp_path):
    sweep_file = write_sweep(tmp_path / "p.yaml", "notebooks: [sleeper]\ngrid: {seed: [0]}\n")
    sweep_dir = tmp_path / "results" / "p"
    in_flight = sweep_dir / ".tmp-old-s0-running"  # what a running sweep has in the folder
    in_flight.mkdir(parents=True)
    # The lock is held until the second sweep has exited: a sweep that waited for it would never exit (timeout).
    with SweepLock(sweep_dir, command="lfd sweep p.yaml (the first one)"):
        out = subprocess.run(
            [sys.executable, "-m", "lfd", "sweep", str(sweep_file), "--results", str(tmp_path / "results")],
            capture_output=True,
            text=True,
            timeout=60,
        )
    assert out.returncode == 2
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and f"PID {os.getpid()}" in lines[0] and "(the first one)" in lines[0], out.stderr
    assert in_flight.is_dir() and not (sweep_dir / "s0").exists()
