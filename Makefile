# Two entry points: `make demo` (the main job on the embedded demo world) and `make test`.
# Both create .venv if it is missing and install the project into it.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test lint install clean

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/ppad demo

lint: $(STAMP)
	$(BIN)/ruff check ppad_opt refine learned tests
	$(BIN)/ruff format --check ppad_opt refine learned tests
	$(BIN)/mypy ppad_opt refine

test: lint
	$(BIN)/pytest tests

clean:
	rm -rf $(VENV) build *.egg-info
