"""Fixtures shared by the test modules."""

import os
import subprocess
import sys

import pytest

# One BLAS and OpenMP thread per test process, as the project kernel has (its kernelspec sets the same): the pytest
# workers share the cores with each other and with the kernels and processes they start, and OpenBLAS's threads
# spin while they wait for work (at two threads on two cores the in-process closed-loop and model tests took 1.2x
# the CPU). Set before numpy is first imported; processes the tests start inherit it.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


@pytest.fixture(scope="session")
def lfd_kernel(tmp_path_factory):
    """The project kernel "lfd" (registered by the set-up command); registered in a temporary prefix if missing."""
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        KernelSpecManager().get_kernel_spec("lfd")
        yield
        return
    except NoSuchKernel:
        pass
    prefix = tmp_path_factory.mktemp("kernel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "ipykernel",
            "install",
            "--prefix",
            str(prefix),
            "--name",
            "lfd",
            "--display-name",
            "Python (lfd)",
            "--env",
            "OMP_NUM_THREADS",
            "1",
        ],
        check=True,
        capture_output=True,
    )
    mp = pytest.MonkeyPatch()
    mp.setenv("JUPYTER_PATH", str(prefix / "share" / "jupyter"))
    yield
    mp.undo()


#: Fixtures of the long tests: Jupyter kernels (the notebooks and the sweeps), a ROS master (tests/ros).
LONG = {"lfd_kernel", "ros_master"}


def pytest_collection_modifyitems(items):
    """The long tests (those using a fixture of :data:`LONG`: Jupyter kernels, a ROS master) run first,
    each group in its own order: they take seconds to tens of seconds each, and one of them starting last would keep
    one pytest-xdist worker busy long after the others ran out of tests.

    pytest-xdist's worksteal hands worker ``w`` of ``n`` the ``w``-th of ``n`` contiguous slices of this list (then
    moves tests from the end of a busy worker's queue to an idle one): every slice starts with its share of the long
    tests, so that they run on every worker at once instead of one after the other on the first."""
    long = [item for item in items if LONG.intersection(item.fixturenames)]
    rest = [item for item in items if not LONG.intersection(item.fixturenames)]
    n = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))
    ordered, left = [], len(items)
    for w in range(n):
        size = left // (n - w)  # worksteal's own split of what is left
        share = long[w::n]
        ordered += share + rest[: size - len(share)]
        rest, left = rest[size - len(share) :], left - size
    items[:] = ordered + rest
