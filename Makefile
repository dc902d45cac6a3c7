# gauge_ros: two commands do everything on a fresh machine.
#   make demo   - build .venv (once) and run the whole mission on a bundled robot
#   make test   - build .venv (once) and run the test suite
#   make lint   - ruff (lint + format check) and mypy, as CI runs them before the tests
# Every target is idempotent: .venv is rebuilt only when a pinned input changes.
# ROS_DISTRO=jazzy: the same targets on a second venv, .venv-jazzy, of the ROS 2 jazzy wheels
# (requirements-jazzy.txt), e.g. `make test ROS_DISTRO=jazzy`; the default is kilted (.venv).

PYTHON ?= python3.11
ROS_DISTRO ?= kilted
ifeq ($(ROS_DISTRO),kilted)
VENV         := .venv
REQUIREMENTS := requirements.txt
else ifeq ($(ROS_DISTRO),jazzy)
VENV         := .venv-jazzy
REQUIREMENTS := requirements-jazzy.txt
else
$(error ROS_DISTRO=$(ROS_DISTRO): gauge_ros builds venvs for kilted and jazzy only; run make ROS_DISTRO=kilted or ROS_DISTRO=jazzy)
endif
# the tests check that the venv they run in is the distro make was asked for
export ROS_DISTRO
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
# their exact release definitions into the venv only, one stamp each; colcon skips them.
# interfaces/<pkg> is kilted's; interfaces/<distro>/<pkg>, where it exists, replaces it for
# that distro (jazzy's tf2_msgs has the same files as kilted's, so it has no folder of its own).
UPSTREAM_IFACES := tf2_msgs control_msgs rosbag2_interfaces
iface_dir = $(if $(wildcard interfaces/$(ROS_DISTRO)/$(1)/package.xml),interfaces/$(ROS_DISTRO)/$(1),interfaces/$(1))
upstream_iface_src = $(wildcard $(call iface_dir,$(1))/msg/*.msg $(call iface_dir,$(1))/srv/*.srv \
                       $(call iface_dir,$(1))/action/*.action) $(call iface_dir,$(1))/CMakeLists.txt \
                       $(call iface_dir,$(1))/package.xml $(call iface_dir,$(1))/pyproject.toml \
                       interfaces/cmake/ros_wheels.cmake

.PHONY: venv test lint demo bench clean

venv: $(VENV)/.stamp-gauge-ros $(UPSTREAM_IFACES:%=$(VENV)/.stamp-iface-%)

$(VENV)/.stamp-deps: $(REQUIREMENTS) requirements-test.txt
	@test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PIP) install --quiet --disable-pip-version-check pip==24.3.1
	$(PIP) install --quiet --disable-pip-version-check -r $(REQUIREMENTS) -r requirements-test.txt
	@touch $@

$(VENV)/.stamp-interfaces: $(VENV)/.stamp-deps $(INTERFACE_SRC)
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps --force-reinstall ./gauge_ros_interfaces
	@rm -rf gauge_ros_interfaces/build
	@touch $@

.SECONDEXPANSION:
$(VENV)/.stamp-iface-%: $(VENV)/.stamp-deps $$(call upstream_iface_src,$$*)
	$(PIP) install --quiet --disable-pip-version-check --no-build-isolation --no-deps --force-reinstall ./$(call iface_dir,$*)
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
# mypy checks against the kilted venv (CI runs `make lint` there); the code branches on the
# distro in gauge_ros/rosdistro.py only.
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
