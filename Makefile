# The two quick-start commands: `make demo` and `make test`.
PYTHON ?= python3
VENV ?= .venv
BIN := $(VENV)/bin
STORE ?= demo-store

.PHONY: demo test lint bench clean

$(BIN)/terrainlog: pyproject.toml
	$(PYTHON) -m venv $(VENV)
	$(BIN)/pip install --quiet --upgrade pip
	$(BIN)/pip install --quiet -e '.[dev]'
	touch $@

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
