# `make reproduce` and `make test` each create .venv on a fresh machine (Python 3.11 + make).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
SCALE ?= quick
OUT ?= runs/latest

.PHONY: install reproduce test lint bench clean

$(BIN)/howwhy: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# The CPU build of torch first: a bare `torch` requirement would pull a CUDA build.
	$(BIN)/pip install torch==2.13.0
	$(BIN)/pip install -e '.[test,distributed]'
	touch $@

install: $(BIN)/howwhy

reproduce: install
	$(BIN)/howwhy reproduce --scale $(SCALE) --out $(OUT)

test: install
	# the pytest script, not `python -m pytest`: the checkout itself must not be on sys.path, so
	# that tests import the installed `howwhy` names only (never a top-level `models`, say)
	JAX_PLATFORMS=cpu $(BIN)/pytest -q

lint: install
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .

bench: install
	for script in benchmarks/[a-z]*.py; do $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) runs
