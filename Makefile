# robodesc: the targets the README names.
#   make demo       set up .venv, then record a few episodes of every implemented task into ./demo_output
#   make test       set up .venv, then run the test suite
#   make test-fast  the inner loop: no simulation (no recorded dataset), nothing slow
#   make lint       ruff check + format check
SHELL := /bin/bash
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.robodesc-installed
export MUJOCO_GL ?= egl

.PHONY: setup demo test test-fast lint bench clean-demo

setup: $(STAMP)

$(STAMP): pyproject.toml scripts/setup.sh
	bash scripts/setup.sh
	touch $(STAMP)

demo: setup
	$(PY) -m robodesc.demo --output_dir demo_output

test: setup
	$(PY) -m pytest -q -m "not gpu"

test-fast: setup
	$(PY) -m pytest -q -m "not slow and not sim and not gpu"

lint: setup
	$(VENV)/bin/ruff check . && $(VENV)/bin/ruff format --check .

clean-demo:
	rm -rf demo_output
