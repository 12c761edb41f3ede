# Two entry points: `make demo` runs the main job, `make test` runs linter and tests.
# Each creates (or refreshes) the local venv .venv first.
PYTHON ?= python3
VENV := .venv
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(VENV)/bin/pip install --quiet --upgrade pip
	$(VENV)/bin/pip install --quiet -e '.[test]'
	touch $(STAMP)

.PHONY: demo test lint venv
venv: $(STAMP)

demo: $(STAMP)
	$(VENV)/bin/canopies-drake run semi_autonomous_harvest --out runs

lint: $(STAMP)
	$(VENV)/bin/ruff check .

test: lint
	$(VENV)/bin/python -m pytest -q $(PYTEST_ARGS)
