# One-line set-up on a fresh machine: `make run` (the paper's LQG scenario with its plots) and `make test`.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin

.PHONY: run test build install

$(BIN)/pendubot: pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e ".[test]"
	touch $@

install: $(BIN)/pendubot

run: install
	$(BIN)/pendubot paper --out results/paper

test: install
	$(BIN)/python -m pytest -q

build: install
	$(BIN)/pendubot build
