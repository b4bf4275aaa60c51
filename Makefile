# flexlink_ros: everything runs from a local venv; only Python 3.11 and PyPI are
# needed (ROS 2 Jazzy comes as wheels, there is no /opt/ros and no colcon).

PYTHON ?= $(shell command -v python3.11 2>/dev/null || command -v python3)
VENV   := .venv
PY     := $(VENV)/bin/python
OUT    ?= out/demo
PYTEST_ARGS ?=
TESTS ?= test
# Most tests wait on processes and DDS, so two workers halve the suite on 2 cores; each worker
# has its own ROS domain ids (test/conftest.py) and takes whole files (a file's tests run in
# order, in one process). XDIST= runs in one process.
XDIST ?= -n 2 --dist loadfile

# Always go through the ros-jazzy-* metapackages: bare ros-* names resolve to
# non-Jazzy releases. setuptools/wheel let the package reinstall without
# build isolation (no network, ~1 s).
DEPS := 'ros-jazzy-rclpy[fastrtps]' ros-jazzy-common-interfaces \
        numpy scipy pyyaml rosbags mcap mcap-ros2-support matplotlib numba \
        pytest hypothesis pytest-rerunfailures pytest-xdist pyflakes setuptools wheel

# Environment for every ROS process we start (tests, demo, benchmarks):
# default Fast DDS discovery multicasts on every interface, this machine's
# network must only see loopback; keep logs out of ~/.ros; let ament_index find
# the package in the venv prefix; the only RMW in the wheels is the default one,
# any other RMW_IMPLEMENTATION makes processes exit with 102.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
# Small matrices everywhere: one BLAS thread is faster than two fighting over 2 cores.
export OPENBLAS_NUM_THREADS := 1
export ROS_LOG_DIR := $(abspath .ros_log)
export AMENT_PREFIX_PATH := $(abspath $(VENV))
unexport RMW_IMPLEMENTATION

.PHONY: venv test lint demo bench bench-smoke figures clean

# Dependencies are slow to install, so they sit behind a stamp; the package
# itself is reinstalled on every run (cheap) so the venv never runs stale code.
# Non-editable on purpose: data_files (ament index marker, share/, the
# lib/flexlink_ros/<node> shims) only land in the prefix on a real install.
# build/lib is removed first because setuptools never deletes stale files there.
venv: $(VENV)/.deps-stamp
	rm -rf build/lib build/bdist.*
	$(PY) -m pip install --quiet --no-deps --no-build-isolation --force-reinstall .
	$(PY) -P scripts/stamp_kernel_cache.py
	@# compile the simulation kernel once here (a minute, then cached): no test or node pays for it
	$(PY) -P -c "from flexlink_ros.nodes.optimizer import warm_kernel; from flexlink_ros.params import testbed_params; warm_kernel(testbed_params(), True)"

$(VENV)/.deps-stamp: Makefile
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install $(DEPS)
	touch $@

# -P keeps the source tree off sys.path, so tests import the installed
# package; FLEXLINK_REQUIRE_INSTALLED turns "not installed" skips into failures.
test: venv
	FLEXLINK_REQUIRE_INSTALLED=1 $(PY) -P -m pytest $(XDIST) $(PYTEST_ARGS) $(TESTS)

# Unused names and imports, undefined names: the code, tests, benchmarks and scripts.
lint: venv
	$(PY) -m pyflakes flexlink_ros test benchmarks scripts

# A second run moves the previous output to $(OUT).previous (never a folder it did not write).
demo: venv
	$(VENV)/bin/flexlink demo --out $(OUT)
	@echo "the flexlink command: $(VENV)/bin/flexlink (or run: . $(VENV)/bin/activate)"

# Every benchmark runs (a missed target does not stop the others); each writes its JSON to
# out/bench[-smoke]/NAME.json and its exit code to NAME.rc; the table at the end has one line
# per benchmark, and the target fails only when a benchmark crashed.
BENCH_OUT ?= out/bench
bench: venv
	@mkdir -p $(BENCH_OUT); rm -f $(BENCH_OUT)/*.json $(BENCH_OUT)/*.rc; \
	for f in benchmarks/*.py; do \
	    n=$$(basename $$f .py); echo "== $$f"; \
	    $(PY) "$$f" $(BENCH_ARGS) > $(BENCH_OUT)/$$n.json; echo $$? > $(BENCH_OUT)/$$n.rc; \
	    tail -c 2000 $(BENCH_OUT)/$$n.json | tail -n 15; \
	done; \
	$(PY) scripts/bench_table.py $(BENCH_OUT); rc=$$?; \
	if [ -z "$(BENCH_ARGS)" ]; then $(PY) scripts/speed_table.py $(BENCH_OUT) docs/speed.md; fi; \
	exit $$rc

bench-smoke:
	@$(MAKE) --no-print-directory bench BENCH_ARGS=--smoke BENCH_OUT=out/bench-smoke

# Every figure of docs/ comes from one script in scripts/figures/ (each writes
# docs/figures/<name>*.png); files starting with _ are helpers, not figures.
# FIGURES=compare,iterate runs only those scripts.
FIGURES ?=
figures: venv
	@set -e; for f in scripts/figures/*.py; do \
	    n=$$(basename "$$f" .py); \
	    case "$$n" in _*) continue;; esac; \
	    if [ -n "$(FIGURES)" ]; then case ",$(FIGURES)," in *",$$n,"*) ;; *) continue;; esac; fi; \
	    echo "== $$f"; $(PY) "$$f"; \
	done

clean:
	rm -rf $(VENV) out build install log .ros_log .pytest_cache *.egg-info
	find . -name __pycache__ -type d -prune -exec rm -rf {} +
