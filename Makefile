# The two commands of the README:  make reproduce  (the paper sweep)  and  make test.
# Both create the virtual environment in .venv on first use (Python 3.11: pybullet ships wheels up to 3.11).
PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
STAMP  := $(VENV)/.installed
LOCK   := requirements.lock
JOBS   ?= 2
SWEEP  ?= params/paper.yaml
RUN    ?=

.PHONY: reproduce test venv lock ros-deps demos view lab screenshots clean-results

# Python caches the byte code of what it imports (.venv, lfd/__pycache__): where PYTHONDONTWRITEBYTECODE is set,
# every process of the tests and sweeps (each kernel, worker and CLI call) would compile its imports from source.
# Cached as they are first imported, not all 8,300 files of the venv at install (30 s).
unexport PYTHONDONTWRITEBYTECODE

venv: $(STAMP)

# The venv without pip (its ensurepip took 6 s of CPU), uv into it by the Python's own pip; where that Python has no
# pip, the venv's own.
define UV_INTO_VENV
test -x $(PY) || $(PYTHON) -m venv --without-pip $(VENV)
test -x $(VENV)/bin/uv || $(PYTHON) -m pip --python $(PY) install --quiet uv==0.13.15 \
    || { $(PY) -m ensurepip --default-pip && $(PY) -m pip install --quiet uv==0.13.15; }
endef

# uv (from PyPI, into the venv) installs the pinned set in requirements.lock as it is, in parallel: --no-deps, as
# the lock lists every package, so nothing is resolved (1 s where resolving .[all,test] took 7 to 19 s, most of it
# building movement-primitives' metadata from its sdist).
$(STAMP): pyproject.toml $(LOCK)
	$(UV_INTO_VENV)
	$(VENV)/bin/uv pip install --quiet --python $(PY) --no-deps -r $(LOCK) -e .
	$(PY) -m ipykernel install --sys-prefix --name lfd --display-name "Python (lfd)" \
	    --env OMP_NUM_THREADS 1 --env OPENBLAS_NUM_THREADS 1 --env MKL_NUM_THREADS 1 >/dev/null
	touch $(STAMP)

# The main job: every notebook over both tasks, seeds 0-2 and K in {auto, 4, 6, 8, 10}, then the results table;
# the default sweep's is published into docs/results/ with its provenance, and the README's results block rewritten.
PUBLISH := $(if $(filter params/paper.yaml,$(SWEEP)),--publish docs/results --readme README.md)
reproduce: $(STAMP)
	$(PY) -m lfd sweep $(SWEEP) --jobs $(JOBS)
	$(PY) -m lfd report results/$(basename $(notdir $(SWEEP))) $(PUBLISH)

# ROS 1 Noetic, as Debian packages it for the system's Python 3.11, for the ROS tests (tests/ros) and 'lfd ros':
# installed when it is missing and this runs as root with apt-get (quietly; a no-op once installed). Otherwise the
# ROS tests skip, each saying the apt-get command. lfd reaches rospy from the venv without Debian's numpy.
ROS_DEBS := ros-core python3-rospy python3-nav-msgs python3-sensor-msgs python3-geometry-msgs python3-tf2-msgs \
            python3-rosbag
ROS_DIRS := $(addprefix /usr/lib/python3/dist-packages/,rospy nav_msgs sensor_msgs geometry_msgs tf2_msgs rosbag)
ros-deps:
	@if ! command -v rosmaster >/dev/null 2>&1 || ! ls -d $(ROS_DIRS) >/dev/null 2>&1; then \
	    if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	        echo "installing ROS 1 Noetic (Debian: $(ROS_DEBS)) for the ROS tests"; \
	        export DEBIAN_FRONTEND=noninteractive; \
	        apt-get install -y -qq --no-install-recommends $(ROS_DEBS) >/dev/null 2>&1 || \
	        { apt-get update -qq >/dev/null 2>&1 && apt-get install -y -qq --no-install-recommends $(ROS_DEBS) >/dev/null 2>&1; } || \
	        echo "could not install ROS 1 Noetic: the ROS tests will skip"; \
	    fi; \
	fi

# requirements.lock again after a change of pyproject.toml's dependencies (tests/test_lock.py checks that the two
# agree): every package for Python 3.11 on any platform, at the versions uv resolves to now.
lock:
	$(UV_INTO_VENV)
	$(VENV)/bin/uv pip compile --quiet pyproject.toml --extra all --extra test --universal --python-version 3.11 \
	    --custom-compile-command 'make lock' -o $(LOCK)

# Lint and format check, then the tests and the static type check (files in pyproject.toml) side by side: the tests
# (pytest-xdist; a worker that runs out of tests takes half of another's) leave a core idle whenever a worker waits
# for a kernel or a process, and mypy takes 8 s of one core from a fresh clone. Its report follows theirs.
# TEST_JOBS workers, one more than JOBS (the cores) to use that idle time.
TEST_JOBS ?= $(shell echo $$(($(JOBS) + 1)))
test: $(STAMP) ros-deps
	$(VENV)/bin/ruff check lfd tests docs
	$(VENV)/bin/ruff format --check lfd tests docs
	$(VENV)/bin/mypy > $(VENV)/mypy.log 2>&1 & mypy=$$!; \
	$(PY) -m pytest -q -n $(TEST_JOBS) --dist worksteal; tests=$$?; \
	wait $$mypy; types=$$?; echo "mypy: $$(cat $(VENV)/mypy.log)"; test $$tests = 0 && test $$types = 0

# Record and plot 10 demonstrations per task into results/demos/<task>/.
demos: $(STAMP)
	$(PY) -m lfd demos --task task1 --n 10 --seed 0 --out results/demos/task1
	$(PY) -m lfd demos --task task2 --n 10 --seed 0 --out results/demos/task2

# Open a run's recordings in the rerun viewer:  make view RUN=results/paper/task1-K6-s0
view: $(STAMP)
	$(PY) -m lfd view $(RUN)

# JupyterLab on 127.0.0.1; Jupyter refuses to run as root unless told, so say so only when root.
lab: $(STAMP)
	$(VENV)/bin/jupyter lab --ip=127.0.0.1 $(if $(filter 0,$(shell id -u)),--allow-root) notebooks/

# PNGs of a run in the rerun web viewer and in JupyterLab (headless Chromium) under docs/screenshots/:
#   make screenshots RUN=results/paper/task1-K6-s0     (needs Chromium: apt-get install chromium)
screenshots: $(STAMP)
	$(PY) docs/screenshots.py $(RUN)
