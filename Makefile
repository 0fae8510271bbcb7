# The two commands of the README: `make demo` and `make test`.
# Each creates .venv if missing and installs what it needs first.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin

.PHONY: demo test install install-dev lint clean

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	  { echo "timbrel needs Python >= 3.11; set PYTHON=python3.11 (or newer)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e .
	@touch $@

$(VENV)/.installed-dev: $(BIN)/python pyproject.toml
	$(BIN)/pip install --quiet -e '.[dev]'
	@touch $@ $(VENV)/.installed

install: $(VENV)/.installed
install-dev: $(VENV)/.installed-dev

demo: install
	$(BIN)/timbrel demo

lint: install-dev
	$(BIN)/ruff check pipeline replay tests
	$(BIN)/ruff format --check pipeline replay tests
	$(BIN)/mypy pipeline replay tests
	$(BIN)/lint-imports

test: lint
	$(BIN)/pytest -n 2 --dist worksteal --durations=15 pipeline replay tests

clean:
	rm -rf $(VENV) build *.egg-info
