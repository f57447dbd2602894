# Local development: a venv with pinned dependencies and the package installed editable.
#   make venv    create/refresh .venv (fast no-op when nothing changed); with the ROS 2
#                command line and launch tools where ../shared/ros2-tools exists
#   make test    run the test suite (real node processes, localhost-only DDS), the linters
#                included (test/test_flake8.py, test_pep257.py, test_mypy.py), not the
#                xslow tier; lists the 25 slowest tests
#   make test-xslow  only the xslow tier (the longest runs and the extra cases of a claim
#                `make test` checks on its hardest case; CI runs it after `make test`;
#                setup.cfg's markers)
#   make check   the unit tests only (in-process and quick: not integration, not slow), the
#                linters included
#   make lint    only the linters: ament_flake8, ament_pep257 and mypy on ptstab_ros/core
#                (ROS 2 style; the same tools and paths as the linter tests)
#   make bench   run the benchmarks in bench/ (print tables, assert nothing)
#   make bench-suite BASELINE=<rev>  `make test` of <rev> and of HEAD (3 times) on fresh
#                clones, back to back, in one table (docs/testing.md)
#   make check-kernels  the core numerics tests (in-process, slow and xslow ones included)
#                once per OpenBLAS kernel (OPENBLAS_CORETYPE), a summary line per kernel
#   make demo    run the demo
PYTHON ?= python3.11
VENV ?= .venv
PY := $(VENV)/bin/python
PACKAGE := ptstab_ros
ROS_AUTOMATIC_DISCOVERY_RANGE ?= LOCALHOST
export ROS_AUTOMATIC_DISCOVERY_RANGE

# The official Jazzy ros2cli/launch wheels (not on any registry): for the tests that run
# `ros2 ...` and launch tests. Not a dependency of the package: a user's ROS 2 installation
# has its own. Absent folder: those tests skip and say why.
ROS2_TOOLS ?= ../shared/ros2-tools
ROS2_TOOLS_WHEELS := $(sort $(wildcard $(ROS2_TOOLS)/*.whl))

.PHONY: venv test test-xslow check lint bench bench-suite demo check-kernels

venv: $(VENV)/.stamp-package $(if $(ROS2_TOOLS_WHEELS),$(VENV)/.stamp-ros2-tools)

$(PY):
	$(PYTHON) -m venv $(VENV)

$(VENV)/.stamp-requirements: requirements.txt | $(PY)
	$(PY) -m pip install -r requirements.txt
	touch $@

# Where pip puts things (checked with pip 23.2 / setuptools 65.5):
# - `pip install .` builds a wheel; wheels have no place for setup.cfg's install_scripts,
#   so the console scripts land in $(VENV)/bin and [install] is ignored; data_files
#   (ament marker, package.xml, config, launch) go to $(VENV)/share.
# - `pip install -e .` without --use-pep517 runs the legacy `setup.py develop`, which does
#   honour [develop] script_dir (scripts only in $(VENV)/lib/$(PACKAGE), not on PATH) and
#   installs no data_files at all.
# - `pip install -e . --use-pep517` (PEP 660): scripts in $(VENV)/bin, no data_files.
# colcon runs setup.py itself: scripts in <prefix>/lib/$(PACKAGE), data_files in share.
# So: a PEP 660 editable install (tests and node processes always run the working tree),
# `setup.py install_data` for the data_files named in setup.py, and links
# lib/$(PACKAGE)/<exe> -> bin/<exe>. The venv is then a complete ament prefix like a colcon
# install (`ros2 run`-style look-ups in test/rosproc.py find lib/$(PACKAGE)/<exe>) and the
# scripts are on PATH as well. setuptools/wheel are pinned in requirements.txt, hence no
# build isolation.
$(VENV)/.stamp-package: $(VENV)/.stamp-requirements setup.py setup.cfg package.xml \
		resource/$(PACKAGE) $(wildcard config/*.yaml launch/*.py)
	$(PY) -m pip install --no-deps --no-build-isolation --use-pep517 -e .
	PYTHONWARNINGS=ignore $(PY) setup.py -q install_data --install-dir $(VENV)
	mkdir -p $(VENV)/lib/$(PACKAGE)
	for exe in $$($(PY) -c "from importlib.metadata import distribution; \
		print(*(e.name for e in distribution('$(PACKAGE)').entry_points \
		if e.group == 'console_scripts'))"); do \
		ln -sfn ../../bin/$$exe $(VENV)/lib/$(PACKAGE)/$$exe; done
	touch $@

# --no-deps: launch_ros asks for the distribution "ament-index-python", which the ROS 2 wheels
# provide as ros-jazzy-ament-index-python; the folder's requirements.txt lists the real ones.
$(VENV)/.stamp-ros2-tools: $(VENV)/.stamp-requirements $(ROS2_TOOLS_WHEELS) \
		$(wildcard $(ROS2_TOOLS)/requirements.txt)
	$(PY) -m pip install --no-deps $(ROS2_TOOLS_WHEELS)
	$(PY) -m pip install -r $(ROS2_TOOLS)/requirements.txt
	touch $@

# Parallel workers (pytest-xdist): one group per test module (test/conftest.py), so a module's
# fixtures are built once and the session's recorded paper run is recorded once.
TEST_WORKERS ?= 3
test: venv
	$(PY) -m pytest -q --durations=25 -n $(TEST_WORKERS) --dist loadgroup -m "not xslow" test

test-xslow: venv
	$(PY) -m pytest -q --durations=25 -m xslow test

# The markers are registered in setup.cfg; test/conftest.py marks every test on a ROS domain.
# Two workers: the linter tests (flake8, mypy: 10-15 s each) beside the unit tests.
CHECK_WORKERS ?= 2
check: venv
	$(PY) -m pytest -q -n $(CHECK_WORKERS) -m "not integration and not slow" test

# Every tool runs; the target fails when any of them finds something. The linter tests
# (pytest -m linter) check the same paths (test/conftest.py LINT_PATHS).
LINT_PATHS := $(PACKAGE) plant_sim test bench launch setup.py
lint: venv
	status=0; \
	$(VENV)/bin/ament_flake8 $(LINT_PATHS) || status=1; \
	$(VENV)/bin/ament_pep257 $(LINT_PATHS) || status=1; \
	$(PY) -m mypy || status=1; \
	exit $$status

# Results must not depend on the BLAS kernel's rounding: the same tests under each kernel
# numpy's OpenBLAS (DYNAMIC_ARCH) has for x86-64. A kernel whose instructions the CPU lacks
# (SkylakeX without AVX-512) dies with SIGILL on a first matrix product: it is skipped with a
# line that says so. OPENBLAS_VERBOSE=2 names the kernel actually used (Zen runs Haswell's).
# The target fails when any runnable kernel fails a test.
KERNELS ?= Prescott Nehalem Sandybridge Haswell SkylakeX Zen
CORE_TESTS := test/test_ple.py test/test_classes.py test/test_design.py \
	test/test_certificate.py test/test_certificate_general.py test/test_laws.py \
	test/test_system.py test/test_extended.py
check-kernels: venv
	status=0; for kernel in $(KERNELS); do \
		if ! (OPENBLAS_CORETYPE=$$kernel $(PY) -c \
			'import numpy; a = numpy.ones((64, 64)); a @ a') >/dev/null 2>&1; then \
			echo "OPENBLAS_CORETYPE=$$kernel: not runnable on this CPU (skipped)"; continue; fi; \
		used=$$(OPENBLAS_CORETYPE=$$kernel OPENBLAS_VERBOSE=2 $(PY) -c 'import numpy' 2>&1 \
			| sed -n 's/^Core: //p' | head -n 1); \
		result=$$(OPENBLAS_CORETYPE=$$kernel $(PY) -m pytest -q -p no:cacheprovider \
			-m 'not integration' $(CORE_TESTS) 2>&1 | tail -n 1) || status=1; \
		echo "OPENBLAS_CORETYPE=$$kernel (kernel $$used): $$result"; \
	done; exit $$status

# bench_test_suite.py runs whole test suites (a baseline revision's and this one's, on fresh
# clones): not part of `make bench`; `make bench-suite BASELINE=<revision>`.
bench: venv
	for script in $(filter-out bench/bench_test_suite.py,$(wildcard bench/bench_*.py)); do \
		$(PY) $$script || exit 1; done

bench-suite: venv
	$(PY) bench/bench_test_suite.py --baseline $(BASELINE) $(if $(RUNS),--runs $(RUNS))

demo: venv
	$(PY) -m $(PACKAGE).demo
