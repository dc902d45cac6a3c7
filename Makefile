# gauge_ros: two commands do everything on a fresh machine.
#   make demo   - build .venv (once) and run the whole mission on a bundled robot
#   make test   - build .venv (once) and run the test suite
#   make lint   - ruff (lint + format check) and mypy, as CI runs them before the tests
# Every target is idempotent: .venv is rebuilt only when a pinned input changes.

PYTHON ?= python3.11
VENV   := .venv
PY     := $(VENV)/bin/python
PIP    := $(VENV)/bin/pip
ROBOT  ?= falling_cat
PYTEST_ARGS ?=
# make test: the whole suite in one process (TEST_LANES=1, the default).  TEST_LANES=2: two
# lanes side by side (test/lanes.py), the tests that start ROS nodes one after another beside
# the others under SCHED_IDLE: 9 min instead of 15 on 2 cores, but real-time ROS tests still
# miss there (a clean clone: 2 of 796 tests, "the motion did not settle"), so not the default.
TEST_LANES ?= 1

INTERFACE_SRC := $(wildcard gauge_ros_interfaces/msg/*.msg gauge_ros_interfaces/srv/*.srv \
                   gauge_ros_interfaces/action/*.action) gauge_ros_interfaces/CMakeLists.txt \
                   gauge_ros_interfaces/package.xml gauge_ros_interfaces/pyproject.toml

# Upstream interface packages that have no PyPI wheel (interfaces/<pkg>/README.md): built from
# their exact kilted definitions into .venv only, one stamp each; colcon skips them.
UPSTREAM_IFACES := tf2_msgs control_msgs rosbag2_interfaces
upstream_iface_src = $(wildcard interfaces/$(1)/msg/*.msg interfaces/$(1)/srv/*.srv \
                       interfaces/$(1)/action/*.action) interfaces/$(1)/CMakeLists.txt \
                       interfaces/$(1)/package.xml interfaces/$(1)/pyproject.toml \
                       interfaces/cmake/ros_wheels.cmake

.PHONY: venv test lint demo bench clean

venv: $(VENV)/.stamp-gauge-ros $(UPSTREAM_IFACES:%=$(VENV)/.stamp-iface-%)

$(VENV)/.stamp-deps: requirements.txt requirements-test.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --disable-pip-version-check pip==24.3.1
	$(PIP) install --quiet --disable-pip-version-check -r requirements.txt -r requirements-test.txt
	@touch $@

$(VENV)/.stamp-interfaces: $(VENV)/.stamp-deps $(INTERFACE_SRC)
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps --force-reinstall ./gauge_ros_interfaces
	@rm -rf gauge_ros_interfaces/build
	@touch $@

.SECONDEXPANSION:
$(VENV)/.stamp-iface-%: $(VENV)/.stamp-deps $$(call upstream_iface_src,$$*)
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps --force-reinstall ./interfaces/$*
	@touch $@

# one pip at a time in the venv, also under make -j (order only: no rebuild when another changes)
$(VENV)/.stamp-iface-tf2_msgs: | $(VENV)/.stamp-gauge-ros
$(VENV)/.stamp-iface-control_msgs: | $(VENV)/.stamp-iface-tf2_msgs
$(VENV)/.stamp-iface-rosbag2_interfaces: | $(VENV)/.stamp-iface-control_msgs

$(VENV)/.stamp-gauge-ros: $(VENV)/.stamp-interfaces setup.py setup.cfg
	$(PIP) install --quiet --disable-pip-version-check --no-deps -e .
	@touch $@

test: venv
ifeq ($(TEST_LANES),1)
	$(PY) -m pytest test $(PYTEST_ARGS)
else
	$(PY) test/lanes.py $(PYTEST_ARGS)
endif

# Configuration: pyproject.toml ([tool.ruff], [tool.mypy]: files and strictness per package).
lint: venv
	$(VENV)/bin/ruff check .
	$(VENV)/bin/ruff format --check .
	$(VENV)/bin/mypy

demo: venv
	$(VENV)/bin/gauge-ros demo --robot $(ROBOT)

bench: venv
	for b in bench/*.py; do $(PY) $$b || exit 1; done

clean:
	rm -rf $(VENV) build gauge_ros_interfaces/build *.egg-info
