# One-line set-up on a fresh machine: `make run` (the paper's LQG scenario with its plots) and `make test`.
# Both install the locked dependency set (requirements.lock) into $(VENV), then this package without deps.
PY ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
LOCK := requirements.lock
UV := uv==0.13.15

.PHONY: run test test-fast test-fmu test-slow build install lock

$(BIN)/pendubot: pyproject.toml $(LOCK)
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q --require-hashes -r $(LOCK)
	$(BIN)/pip install -q --no-deps -e .
	touch $@

install: $(BIN)/pendubot

run: install
	$(BIN)/pendubot paper --out results/paper

test: install
	$(BIN)/python -m pytest -q

# The suite's three tiers (pyproject.toml's markers; docs/testing.md): `make test` runs all of them.
# test-fast: plain modules, scenario files, the design, the batch engine against stored references (no FMU built
# or loaded), within a minute; test-fmu: the FMUs built and run; test-slow: the longest (minutes each).
test-fast: install
	$(BIN)/python -m pytest -q -m fast

test-fmu: install
	$(BIN)/python -m pytest -q -m fmu

test-slow: install
	$(BIN)/python -m pytest -q -m slow

build: install
	$(BIN)/pendubot build

# Regenerate requirements.lock from the ranges in pyproject.toml: one resolution for Python 3.11 to 3.13
# (the fewest versions across them), with hashes.
lock: install
	$(BIN)/pip install -q $(UV)
	$(BIN)/uv pip compile pyproject.toml --extra test --universal --python-version 3.11 --fork-strategy fewest \
	    --generate-hashes -o $(LOCK)
