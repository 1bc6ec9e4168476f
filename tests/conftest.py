"""Fixtures shared by the test modules."""

import json
import os
import sys

import pytest

# One BLAS and OpenMP thread per test process, as the project kernel has (its kernelspec sets the same): the pytest
# workers share the cores with each other and with the kernels and processes they start, and OpenBLAS's threads
# spin while they wait for work (at two threads on two cores the in-process closed-loop and model tests took 1.2x
# the CPU). Set before numpy is first imported; processes the tests start inherit it.
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


#: What the tests' copy of the "lfd" kernel runs instead of ``-m ipykernel_launcher``: the launcher's own two lines
#: (the working folder off sys.path, then the kernel app), with debugpy blocked. ipykernel imports debugpy at start
#: for the debugger, which no test uses: 0.25 s of a kernel start's 0.8 s of CPU, over the ~40 kernels of a run.
#: Everything else is the registered kernelspec's: the same Python, flags, sys.path and environment, so the
#: notebooks run as they do in a user's kernel (only ``sys.argv[0]`` reads ``-c``).
NO_DEBUGGER = (
    "import sys; sys.modules['debugpy'] = None\n"
    "if sys.path[0] == '': del sys.path[0]\n"
    "from ipykernel import kernelapp; kernelapp.launch_new_instance()"
)


@pytest.fixture(scope="session")
def lfd_kernel(tmp_path_factory):
    """The project kernel "lfd" (registered by the set-up command; as ``make venv`` does it when missing), as a
    copy without the debugger (:data:`NO_DEBUGGER`) first on a temporary JUPYTER_PATH, which the processes the
    tests start (the sweep's workers, ``lfd sweep``) inherit."""
    from jupyter_client.kernelspec import KernelSpecManager, NoSuchKernel

    try:
        spec = KernelSpecManager().get_kernel_spec("lfd").to_dict()
    except NoSuchKernel:
        threads = dict.fromkeys(("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"), "1")
        argv = [sys.executable, "-Xfrozen_modules=off", "-m", "ipykernel_launcher", "-f", "{connection_file}"]
        spec = dict(argv=argv, display_name="Python (lfd)", language="python", env=threads, metadata={})
    argv = list(spec["argv"])
    for i in range(len(argv) - 1):
        if argv[i : i + 2] == ["-m", "ipykernel_launcher"]:
            argv[i : i + 2] = ["-c", NO_DEBUGGER]
            break
    spec.update(argv=argv, metadata={**spec.get("metadata", {}), "debugger": False})
    path = tmp_path_factory.mktemp("jupyter")
    (path / "kernels" / "lfd").mkdir(parents=True)
    (path / "kernels" / "lfd" / "kernel.json").write_text(json.dumps(spec, indent=1))
    mp = pytest.MonkeyPatch()
    mp.setenv("JUPYTER_PATH", os.pathsep.join([str(path), *filter(None, [os.environ.get("JUPYTER_PATH")])]))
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
