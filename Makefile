# The two commands: `make demo` and `make test`. Both create .venv on first use.
VENV := $(CURDIR)/.venv
PY := $(VENV)/bin/python
# What sourcing a ROS 2 setup file would do for the venv prefix; DDS stays on loopback.
export AMENT_PREFIX_PATH := $(VENV)
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export PATH := $(VENV)/bin:$(PATH)

.PHONY: setup demo test lint bench-render

setup:
	@bash scripts/setup_env.sh

demo: setup
	@$(VENV)/bin/sesc demo

test: setup
	$(VENV)/bin/ruff check sesc_ros test scripts launch
	$(PY) -m pytest -q test

lint: setup
	$(VENV)/bin/ruff check sesc_ros test scripts launch
