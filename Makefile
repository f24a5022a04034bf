# Two commands do all the set-up on a fresh machine:
#   make demo   set up .venv, run the headless simulated walk, write out/demo/
#   make test   set up .venv, lint, run the test suite
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed
# DDS stays on loopback; each run gets its own domain unless the caller chose one.
export ROS_AUTOMATIC_DISCOVERY_RANGE := LOCALHOST
export ROS_DOMAIN_ID ?= $(shell echo $$(( $$$$ % 100 + 101 )))
export AMENT_PREFIX_PATH := $(abspath $(VENV))
export MPLBACKEND := Agg

.PHONY: setup test lint format demo bench experiments clean fuzz-soak restart-experiment

setup: $(STAMP)

$(STAMP): requirements.txt requirements-dev.txt setup.py setup.cfg
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -r requirements-dev.txt
	$(BIN)/python -m pip install --quiet --no-deps --no-build-isolation -e .
	touch $(STAMP)

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

format: setup
	$(BIN)/ruff format .
	$(BIN)/ruff check --fix .

test: lint
	$(BIN)/python -m pytest -q -rs --durations=15 test

demo: setup
	$(BIN)/nao-walk demo --out out/demo

# the fuzz test of test/test_fuzz.py for FUZZ_SOAK_S seconds of walking (default 120)
fuzz-soak: setup
	FUZZ_SOAK_S=$${FUZZ_SOAK_S:-120} $(BIN)/python -m pytest -q -s test/test_fuzz.py

# kill -9 and restart each walk node 20 times in a 60 s lockstep walk, with and without the
# take-over of the walk's state (docs/operations.md, Restarts; ~40 min)
restart-experiment: setup
	$(BIN)/python -m walk_control.tools.restart_experiment --restarts 20 --seconds 60 \
		--seed 13 --json out/restart_experiment.json

bench: setup
	$(BIN)/nao-walk bench

experiments: setup
	$(BIN)/nao-walk experiment all

clean:
	rm -rf build install log out *.egg-info
