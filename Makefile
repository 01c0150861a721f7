# The two commands of the README: `make demo` and `make test`. Both create .venv when missing and
# install the project with its pinned development environment (constraints.txt) first.
PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: demo test test-all lint bench clean mutate browser-deps

$(BIN)/python:
	$(PYTHON) -m venv $(VENV)

$(STAMP): $(BIN)/python pyproject.toml constraints.txt
	$(BIN)/python -m pip install -q --upgrade pip==24.3.1
	$(BIN)/python -m pip install -q -c constraints.txt -e '.[dev]'
	touch $(STAMP)

demo: $(STAMP)
	$(BIN)/sttrack demo

test: $(STAMP)
	$(BIN)/python -m pytest -q

test-all: $(STAMP)
	$(BIN)/python -m pytest -q -m ''

# Mutation testing on a temporary copy of git HEAD (docs/testing.md), at the lowest priority of the
# shared machine; e.g. make mutate MUTATE_ARGS="--budget-min 10" (minutes per module) or "--sample 20"
mutate: $(STAMP)
	nice -n 15 $(BIN)/python mutation/run.py $(MUTATE_ARGS)

lint: $(STAMP)
	$(BIN)/ruff check src tests benchmarks
	$(BIN)/mypy

# Headless Chromium from Debian for the `sttrack view` browser test (tests/view/test_browser.py,
# marked slow; skipped with this hint when /usr/bin/chromium is absent). Needs root.
browser-deps:
	apt-get update && apt-get install -y --no-install-recommends chromium chromium-driver fonts-dejavu-core

clean:
	rm -rf $(VENV) build *.egg-info src/*.egg-info
