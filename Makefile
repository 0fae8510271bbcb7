# The two commands of the README: `make demo` and `make test`.
# Each creates .venv if missing and installs what it needs first, at the exact
# versions of constraints.txt; `make constraints` refreshes those on purpose.
PYTHON      ?= python3
VENV        := .venv
BIN         := $(VENV)/bin
CONSTRAINTS := constraints.txt

.PHONY: demo test install install-dev lint constraints clean

$(BIN)/python:
	@$(PYTHON) -c 'import sys; sys.exit(sys.version_info < (3, 11))' || \
	  { echo "timbrel needs Python >= 3.11; set PYTHON=python3.11 (or newer)"; exit 1; }
	$(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip

$(VENV)/.installed: $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) -e .
	@touch $@

$(VENV)/.installed-dev: $(BIN)/python pyproject.toml $(CONSTRAINTS)
	$(BIN)/pip install --quiet -c $(CONSTRAINTS) -e '.[dev]'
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

# The newest versions pyproject.toml allows, installed, then written to constraints.txt.
constraints: $(BIN)/python
	$(BIN)/pip install --quiet --upgrade --upgrade-strategy eager -e '.[dev]'
	{ echo "# Exact versions that \`make install\` and \`make test\` install (pip install -c constraints.txt ...)."; \
	  echo "# Made with Python $$($(BIN)/python -c 'import platform as p; print(p.python_version(), "on", p.system(), p.machine())') by \`make constraints\`, which refreshes them on purpose."; \
	  $(BIN)/pip freeze --exclude-editable | grep -v -i '^timbrel'; } > $(CONSTRAINTS)
	@touch $(VENV)/.installed-dev $(VENV)/.installed

clean:
	rm -rf $(VENV) build *.egg-info
