# Two entry points: `make demo` (the main job on the embedded demo world) and `make test`.
# Both create .venv if it is missing and install the project into it from the lock.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
PIP := $(BIN)/python -m pip
STAMP := $(VENV)/.installed
LOCK := requirements/lock.txt
# torch first, from the CPU wheel: a bare `torch` requirement would pull a CUDA build
TORCH := torch==2.13.0

.PHONY: demo test lint check-lock install lock clean

# pip, setuptools and wheel come from the lock too, and the project is built with them
# (--no-build-isolation), so nothing in the install floats.
$(STAMP): pyproject.toml $(LOCK)
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(PIP) install -q -c $(LOCK) pip setuptools wheel
	$(PIP) install -q -c $(LOCK) $(TORCH)
	$(PIP) install -q -c $(LOCK) --no-build-isolation -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/ppad demo

# fails when the installed environment differs from the lock (missing, extra or other versions)
check-lock: $(STAMP)
	$(PIP) check
	$(BIN)/python tools/check_lock.py $(LOCK)

lint: check-lock
	$(BIN)/ruff check ppad_opt refine learned tests tools
	$(BIN)/ruff format --check ppad_opt refine learned tests tools
	$(BIN)/mypy ppad_opt refine learned tools

test: lint
	$(BIN)/pytest tests

# Regenerate the lock on purpose: resolve pyproject.toml's ranges afresh in a throw-away venv
# and freeze every package in it. Run after changing a dependency; commit both files together.
LOCK_VENV := build/lock-venv
lock:
	rm -rf $(LOCK_VENV)
	$(PYTHON) -m venv $(LOCK_VENV)
	$(LOCK_VENV)/bin/python -m pip install -q --upgrade pip setuptools wheel
	$(LOCK_VENV)/bin/python -m pip install -q $(TORCH)
	$(LOCK_VENV)/bin/python -m pip install -q --no-build-isolation -e '.[dev]'
	$(LOCK_VENV)/bin/python tools/check_lock.py --write $(LOCK)
	rm -rf $(LOCK_VENV)

clean:
	rm -rf $(VENV) build *.egg-info
