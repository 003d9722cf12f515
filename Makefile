# tvtools: every target bootstraps .venv from nothing (only Python 3.11 and git needed).
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba-cache
export PATH := $(CURDIR)/$(BIN):$(PATH)

.PHONY: all demo test stress bench man lint clean venv

all: test

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet -e '.[dev,genicam]'
	touch $(STAMP)

venv: $(STAMP)

demo: $(STAMP)
	bash examples/demo.sh demo-out

test: $(STAMP)
	$(BIN)/python -m pytest -q

stress: $(STAMP)
	$(BIN)/python -m pytest -q -m stress -o addopts=""

bench: $(STAMP)
	$(BIN)/python bench/run_all.py

man: $(STAMP)
	$(BIN)/python -m tvtools.cli.manpages --check man

lint: $(STAMP)
	$(BIN)/ruff check tvtools tests bench
	$(BIN)/python -m tvtools.cli.manpages --check man

clean:
	rm -rf $(VENV) demo-out bench-out .numba-cache .pytest_cache .hypothesis
