# The two quick-start commands: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STORE ?= demo-store

.PHONY: demo test lint bench clean

LOCK := requirements/dev.txt

.PHONY: lock

# The venv is installed with the lock as constraints: the same tools on every fresh clone.
$(BIN)/terrainlog: pyproject.toml $(LOCK)
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet -c $(LOCK) pip
	$(BIN)/pip install --quiet -c $(LOCK) -e '.[dev]'
	touch $@

# Re-resolve the dev environment from pyproject.toml alone and write it to the lock.
lock:
	rm -rf .lock-venv
	$(PYTHON) -m venv .lock-venv
	.lock-venv/bin/pip install --quiet --upgrade pip
	.lock-venv/bin/pip install --quiet -e '.[dev]'
	{ sed -n '/^#/p' $(LOCK); .lock-venv/bin/pip freeze --all --exclude-editable \
	    | sed 's/^torch==\([0-9.]*\)+cpu$$/torch==\1/' | sort -f; } > $(LOCK).new
	mv $(LOCK).new $(LOCK)
	rm -rf .lock-venv
	@echo "$(LOCK) rewritten; run 'make clean test' to check it"

# Set up, then ingest the bundled BorealTC sample into ./demo-store and list what it holds.
demo: $(BIN)/terrainlog
	$(BIN)/terrainlog ingest data/sample/borealtc --profile husky-borealtc --store $(STORE)
	$(BIN)/terrainlog logs --store $(STORE)

lint: $(BIN)/terrainlog
	$(BIN)/ruff check terrainlog tests bench web
	$(BIN)/ruff format --check terrainlog tests bench web
	$(BIN)/mypy

# Set up, then lint, type-check and run the default test suite (slow tests: -m slow).
test: lint
	$(BIN)/pytest -q

bench: $(BIN)/terrainlog
	$(BIN)/python bench/ingest_throughput.py
	$(BIN)/python bench/read_normalized.py

clean:
	rm -rf $(VENV) $(STORE) .pytest_cache .mypy_cache .ruff_cache
