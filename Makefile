# dandelion: one-command set-up, tests, demo and benchmarks.
#   make setup   Debian ROS packages (only missing ones), .venv (pinned PyPI set), catkin workspace .ws
#   make demo    the main job: the full system with simulated drones, headless (N_DRONES=10 HANDS=2: both hands)
#   make test    every test: pytest (unit, protocol, real clients) and the rostests, in one process (TEST_JOBS)
#   make test-fast  the unit lane only (pure code and protocol cores, stepped time)
#   make bench   the benchmarks under bench/ (figures and ratios, never pass/fail on time; bench_scale.py --quick
#                unless BENCH_SCALE_ARGS="..." gives its arguments: docs/scaling.md)
SHELL := /bin/bash
.DEFAULT_GOAL := help
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
VENV := $(ROOT)/.venv
WS := $(ROOT)/.ws
PY := $(VENV)/bin/python
# Debian's python, not pyenv's: only it sees rospy/genpy/empy 3.
SYSPY := /usr/bin/python3
export PATH := $(VENV)/bin:/usr/bin:/bin:/usr/sbin:/sbin:$(PATH)
ENV := source $(WS)/devel/setup.bash &&
PYTEST_ARGS ?=
# make demo N_DRONES=10 HANDS=2: ten simulated drones (config/sim/crazyflies_N.yaml), both hands, one process per radio
N_DRONES ?= 3
HANDS ?= 1
# Parallel workers (pytest-xdist); tests/conftest.py says what stays together; 0: one process. make test runs in
# one process by default: on this 2-core machine two simulated systems side by side (two rostests at once)
# starve each other's links and mocap, and the real-time asserts fail (docs/testing.md). The unit lane is pure
# and runs on two workers.
TEST_JOBS ?= 0
FAST_JOBS ?= 2
xdist = $(if $(filter 0,$(1)),-p no:xdist,-n $(1) --dist loadgroup --no-loadscope-reorder)

.PHONY: help setup apt venv ws ws-source test test-fast demo bench clean

help:
	@sed -n '2,7p' $(ROOT)/Makefile

setup: apt venv ws
	@bash $(ROOT)/tools/npm-setup.sh

apt:
	@bash $(ROOT)/tools/apt-setup.sh

venv: $(VENV)/.installed

$(VENV)/.installed: $(ROOT)/requirements.txt $(ROOT)/constraints.txt $(ROOT)/tools/venv/dandelion_venv_first.py
	@[ -x $(PY) ] || { echo "venv: creating $(VENV) from $(SYSPY) --system-site-packages"; \
	  $(SYSPY) -m venv --system-site-packages $(VENV); }
	@echo "venv: installing the pinned PyPI set"
	@# --ignore-installed: the venv sees Debian's dist-packages, and pip would otherwise take a Debian package
	@# of the pinned version (python3-hyperlink, python3-sortedcontainers, ...) as installed, leaving the venv
	@# without its own copy.
	@# A machine's pip configuration may list index locations that do not exist; pip warns once per package
	@# and location (dozens of lines). They are counted here and said once; every other line is shown.
	@set -o pipefail; $(PY) -m pip install -q --disable-pip-version-check --ignore-installed -r $(ROOT)/requirements.txt \
	  -c $(ROOT)/constraints.txt 2>&1 | awk '/is ignored: it is neither a file nor a directory/ {n++; next} {print} \
	  END {if (n) print "venv: pip skipped " n " lookups in index locations of the machine pip configuration that do not exist (pip config list)"}'
	@if $(PY) -m pip list --local 2>/dev/null | grep -qi '^empy '; then \
	  echo "venv: empy was pip-installed into the venv; removing it (catkin needs Debian's empy 3)"; \
	  $(PY) -m pip uninstall -y -q empy; fi
	@site=$$($(PY) -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])') && \
	  cp $(ROOT)/tools/venv/dandelion_venv_first.py $$site/ && \
	  echo "import dandelion_venv_first" > $$site/dandelion_venv_first.pth
	@touch $@

# The source space is a link farm of the package (tools/ws-source.sh says why), laid out before catkin runs.
ws: ws-source $(WS)/devel/.built

ws-source:
	@bash $(ROOT)/tools/ws-source.sh $(ROOT) $(WS)

# Rebuild only when what catkin generates from changes (messages, services, build files, env hooks);
# --force-cmake because CMake globs msg/ and srv/ only when it configures, so a new .msg needs it.
WS_INPUTS := $(ROOT)/package.xml $(ROOT)/CMakeLists.txt $(ROOT)/setup.py \
  $(wildcard $(ROOT)/msg/*.msg $(ROOT)/srv/*.srv $(ROOT)/env-hooks/* $(ROOT)/nodes/* $(ROOT)/tests/ros/*.test)
$(WS)/devel/.built: $(VENV)/.installed $(WS_INPUTS) $(ROOT)/tools/ws-source.sh
	@echo "ws: catkin_make in $(WS) (python: $(PY))"
	@cd $(WS) && catkin_make --force-cmake -DPYTHON_EXECUTABLE=$(PY) -DCATKIN_ENABLE_TESTING=ON > $(WS)/catkin_make.log 2>&1 \
	  || { tail -40 $(WS)/catkin_make.log; echo "ws: catkin_make failed, full log in $(WS)/catkin_make.log"; exit 1; }
	@touch $@

test: setup
	@$(ENV) cd $(ROOT) && $(PY) -m pytest $(call xdist,$(TEST_JOBS)) $(PYTEST_ARGS) tests

# The fast lane: pure code and protocol cores in stepped time (markers: tests/conftest.py).
test-fast: setup
	@$(ENV) cd $(ROOT) && $(PY) -m pytest -m unit $(call xdist,$(FAST_JOBS)) $(PYTEST_ARGS) tests

demo: setup
	@$(ENV) cd $(ROOT) && $(PY) -m dandelion.demo --n-drones $(N_DRONES) --hands $(HANDS) $(DEMO_ARGS)

bench: setup
	@$(ENV) cd $(ROOT) && $(PY) bench/run_all.py $(BENCH_ARGS)

clean:
	rm -rf $(WS)
