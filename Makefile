# `make reproduce` and `make test` each create .venv on a fresh machine (Python 3.11 + make).
PYTHON ?= python3.11
VENV := .venv
BIN := $(VENV)/bin
SCALE ?= quick
OUT ?= runs/latest
# Where pip finds torch (opt-in). Left empty, `pip install torch==2.13.0` takes pip's own
# choice: from the public index on Linux that is the CUDA build with its nvidia-* wheels
# (gigabytes). On a machine without a GPU, PyTorch's CPU index gives the CPU build instead:
#   make TORCH_INDEX=https://download.pytorch.org/whl/cpu
TORCH_INDEX ?=

.PHONY: install reproduce test browser lint docs bench clean

$(BIN)/howwhy: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --upgrade pip
	# torch first, from TORCH_INDEX when given; the project's own `torch>=2.13.0` then keeps it
	$(BIN)/pip install torch==2.13.0$(if $(TORCH_INDEX), --index-url $(TORCH_INDEX))
	$(BIN)/pip install -e '.[test,distributed]'
	touch $@

.DEFAULT_GOAL := install
install: $(BIN)/howwhy
	@echo "howwhy is installed in $(VENV): run $(BIN)/howwhy, or 'source $(BIN)/activate' first to have 'howwhy' on the PATH"

reproduce: install
	$(BIN)/howwhy reproduce --scale $(SCALE) --out $(OUT)

# The browser tests (tests/conftest.py's `browser` fixture) drive a system Chromium; Playwright's
# own browser download is not used. As root (CI), Debian's chromium is installed when missing;
# otherwise the browser tests skip, and this says why without failing. The accessibility tests
# inject axe-core, installed from npm into tests/node_modules (npm from Debian when missing).
AXE_VERSION := 4.14.1
AXE := tests/node_modules/axe-core/axe.min.js

browser:
	@if command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 \
		|| [ -n "$${HOWWHY_CHROMIUM:-}" ]; then \
		:; \
	elif [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
		{ apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y chromium; } \
			|| echo "browser: apt-get install chromium failed; the browser tests will be skipped"; \
	else \
		echo "browser: no chromium on PATH and not root with apt-get;" \
			"the browser tests will be skipped (install chromium or set HOWWHY_CHROMIUM)"; \
	fi
	@if [ -f $(AXE) ] || [ -n "$${HOWWHY_AXE:-}" ]; then \
		:; \
	else \
		if ! command -v npm >/dev/null 2>&1 && [ "$$(id -u)" = 0 ] \
			&& command -v apt-get >/dev/null 2>&1; then \
			{ apt-get update && DEBIAN_FRONTEND=noninteractive apt-get install -y npm; } \
				|| echo "browser: apt-get install npm failed"; \
		fi; \
		if command -v npm >/dev/null 2>&1; then \
			npm install --prefix tests --no-save --no-package-lock --no-audit --no-fund \
				axe-core@$(AXE_VERSION) \
				|| echo "browser: npm install axe-core failed; the accessibility tests will be skipped"; \
		else \
			echo "browser: no npm; the accessibility tests will be skipped (or set HOWWHY_AXE)"; \
		fi; \
	fi

test: install browser
	# the pytest script, not `python -m pytest`: the checkout itself must not be on sys.path, so
	# that tests import the installed `howwhy` names only (never a top-level `models`, say)
	JAX_PLATFORMS=cpu $(BIN)/pytest -q

lint: install
	$(BIN)/ruff format --check .
	$(BIN)/ruff check .
	# the Protocols and their implementations ([tool.mypy] in pyproject.toml lists the modules)
	$(BIN)/mypy

# The manual (mkdocs.yml) into site/; --strict makes every warning an error, as in CI. Run as
# `python -m mkdocs` so that .venv/bin, whose `howwhy` script griffe would take for the package,
# stays off sys.path.
$(VENV)/.docs-installed: pyproject.toml $(BIN)/howwhy
	$(BIN)/pip install -e '.[docs]'
	touch $@

docs: $(VENV)/.docs-installed
	NO_MKDOCS_2_WARNING=1 $(BIN)/python -m mkdocs build --strict

bench: install
	for script in benchmarks/[a-z]*.py; do $(BIN)/python $$script || exit 1; done

clean:
	rm -rf $(VENV) runs tests/node_modules
