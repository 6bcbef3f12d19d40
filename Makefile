# One venv, created on first use; every target runs through it.
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
PYTHON := $(BIN)/python
STAMP := $(VENV)/.installed

.PHONY: venv codegen test lint verify fit report bench clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[dev]'
	touch $(STAMP)

## codegen: the main job (generates, compiles and summarises the C controller)
codegen: venv
	$(PYTHON) -m design verify

## test: the whole test suite
test: venv
	$(PYTHON) -m pytest -q

lint: venv
	$(BIN)/ruff check design codegen harness tests

verify: venv
	$(PYTHON) -m design verify

fit: venv
	$(PYTHON) -m design fit

clean:
	rm -rf build report
