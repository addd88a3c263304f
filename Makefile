# tyre_soil_ros: the two commands of the README, and the rest.
#   make demo   set up (first time) and run the main job on the default soil
#   make test   set up (first time) and run the whole test suite
SHELL := /bin/bash
PYTHON ?= python3
VENV := .venv
PY := $(VENV)/bin/python
PKG := tyre_soil_ros
EXES := simulator estimator controller planner bringup vehicle_host vehicle_simulator vehicle_planner tyre-soil
OUT ?= build/demo
export ROS_LOG_DIR := $(CURDIR)/build/ros_log
export AMENT_PREFIX_PATH := $(CURDIR)/$(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PYTHONDONTWRITEBYTECODE := 1
export MPLBACKEND := Agg

.PHONY: venv install demo test test-core lint bench soak clean

# The venv, from pinned requirements (re-made when they change).
$(VENV)/.deps: requirements.txt constraints.txt
	test -x $(PY) || $(PYTHON) -m venv $(VENV)
	$(PY) -m pip install -q --disable-pip-version-check -r requirements.txt -c constraints.txt
	touch $@

venv: $(VENV)/.deps

# A non-editable install (data_files land in share/), re-done every time so it is never stale,
# plus lib/<pkg>/<exe> links so that `ros2 run tyre_soil_ros <exe>` finds the executables.
install: venv
	set -o pipefail; $(PY) -m pip install -q --disable-pip-version-check --no-deps \
	    --no-build-isolation --force-reinstall . 2>&1 | { grep -v '^WARNING: Location' || true; }
	cd /tmp && $(CURDIR)/$(PY) -c 'import tyre_soil_ros' || { echo 'install failed'; exit 1; }
	mkdir -p $(VENV)/lib/$(PKG) build/ros_log
	for exe in $(EXES); do ln -sf ../../bin/$$exe $(VENV)/lib/$(PKG)/$$exe; done
	rm -rf build/lib build/bdist* *.egg-info

demo: install
	$(VENV)/bin/tyre-soil demo --out $(OUT)

# The README's picture (doc/img/closed_loop.png, committed) from the main job's plot.
.PHONY: readme-figure
readme-figure: demo
	$(PY) doc/readme_figure.py $(OUT)

test: install
	$(VENV)/bin/python -m pytest -p no:cacheprovider test

# The DDS-free tier: the core and the nodes' loop logic, with every ROS import blocked.
test-core: install
	TYRE_SOIL_NO_ROS=1 $(VENV)/bin/python -m pytest -p no:cacheprovider test/core test/loop

lint: venv
	$(VENV)/bin/flake8 $(PKG) test bench setup.py

bench: install
	$(VENV)/bin/python bench/run_all.py

# The integration suite 50 times in a row, then a one-hour closed-loop run whose memory must
# stay flat (about 2.5 h here: 50 x 107 s + 1 h; bench/soak.py --help for shorter runs).
soak: install
	$(VENV)/bin/python bench/soak.py

clean:
	rm -rf build *.egg-info
