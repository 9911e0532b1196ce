# One entry point for everything: `make demo`, `make test`. Each target does the set-up it needs
# (venv with pinned wheels, colcon build of ros2_ws) and skips what is already up to date.
SHELL := /bin/bash
PYTHON ?= python3.11
VENV := .venv
VENV_STAMP := $(VENV)/.requirements-installed
BUILD_STAMP := ros2_ws/install/.built
WS_SOURCES := $(shell find ros2_ws/src -type f -not -path '*/__pycache__/*' -not -name '*.pyc')
IN_ENV := source tools/env.sh &&
PYTEST_ARGS ?=

.PHONY: setup lint demo test test-fast compare robustness bench bench-loop model-report clean

setup: $(BUILD_STAMP)

$(VENV_STAMP): requirements.txt tools/setup_venv.sh tools/fix_cmake_exports.py tools/install_ros2_shim.py tools/ros2_shim.py
	bash tools/setup_venv.sh $(PYTHON) $(VENV)
	touch $@

$(BUILD_STAMP): $(VENV_STAMP) $(WS_SOURCES)
	$(IN_ENV) cd ros2_ws && colcon --log-base log build --symlink-install \
	    --event-handlers console_direct- --cmake-args -DBUILD_TESTING=OFF -DPython3_EXECUTABLE=$(CURDIR)/$(VENV)/bin/python
	touch $@

demo: $(BUILD_STAMP)
	$(IN_ENV) ros2 run lambda_bringup experiment --path eight --controller r-nlc --record results/demo/eight_r-nlc.mcap

lint: $(VENV_STAMP)
	$(VENV)/bin/ruff check .

test: lint $(BUILD_STAMP)
	$(IN_ENV) python -m pytest $(PYTEST_ARGS)

# the inner loop: the lint and every unit test (package tests, repository checks)
test-fast: lint $(BUILD_STAMP)
	$(IN_ENV) python -m pytest -m "unit and not slow" $(PYTEST_ARGS)

compare: $(BUILD_STAMP)
	$(IN_ENV) ros2 run lambda_bringup compare

robustness: $(BUILD_STAMP)
	$(IN_ENV) ros2 run lambda_bringup robustness

model-report: $(BUILD_STAMP)
	$(IN_ENV) ros2 run lambda_bringup model_report --json results/model_report.json

bench: $(BUILD_STAMP)
	$(IN_ENV) python bench/numeric.py
	$(IN_ENV) python bench/loop.py

bench-loop: $(BUILD_STAMP)
	$(IN_ENV) python bench/loop.py --effects

clean:
	rm -rf ros2_ws/build ros2_ws/install ros2_ws/log
